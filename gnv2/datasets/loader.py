"""DataLoader assembly: deterministic per-epoch order (single process or DDP), collate to the batch contract."""

import os

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader, DistributedSampler, Sampler

from gnv2.datasets.dataset import YoloDataset


class ShuffleSampler(Sampler):
    """Single-process order: a permutation drawn from a torch.Generator seeded with seed + epoch.

    Seeding per epoch (rather than advancing one generator) makes epoch k's order independent of how
    many epochs ran before in this process, which is what a resumed run needs.
    """

    def __init__(self, n: int, shuffle: bool, seed: int = 0):
        self.n, self.shuffle, self.seed, self.epoch = n, shuffle, seed, 0

    def set_epoch(self, epoch: int):
        self.epoch = epoch

    def __iter__(self):
        if not self.shuffle:
            return iter(range(self.n))
        g = torch.Generator()
        g.manual_seed(self.seed + self.epoch)
        return iter(torch.randperm(self.n, generator=g).tolist())

    def __len__(self):
        return self.n


class EpochSampler(Sampler):
    """Tags each index with the dataset's current (epoch, mosaic) so workers need no shared state."""

    def __init__(self, base, dataset):
        self.base, self.dataset = base, dataset

    def __iter__(self):
        epoch, mosaic, skip = self.dataset.epoch, self.dataset.mosaic, self.dataset.skip_next
        self.dataset.skip_next = 0
        self.base.set_epoch(epoch)
        for k, index in enumerate(self.base):
            if k >= skip:
                yield (index, epoch, mosaic)

    def __len__(self):
        return len(self.base)


def collate(items):
    """Stack items into the batch contract: images uint8 (B,3,S,S) RGB, targets (M,6) [i, cls, xyxy]."""
    images = np.stack([it["image"] for it in items])  # (B, S, S, 3) BGR
    images = torch.from_numpy(np.ascontiguousarray(images[..., ::-1].transpose(0, 3, 1, 2)))
    counts = [len(it["classes"]) for it in items]
    index = np.repeat(np.arange(len(items), dtype=np.float32), counts)
    classes = np.concatenate([it["classes"] for it in items]).astype(np.float32)
    boxes = np.concatenate([it["boxes"] for it in items]).reshape(-1, 4).astype(np.float32)
    targets = np.concatenate([index[:, None], classes[:, None], boxes], 1)
    return {
        "images": images,
        "targets": torch.from_numpy(targets),
        "paths": [it["path"] for it in items],
        "orig_shapes": [it["orig_shape"] for it in items],
        "ratio_pad": [it["ratio_pad"] for it in items],
    }


def _init_worker(_worker_id):
    # Each worker is one process on one core: OpenCV's own thread pool would only oversubscribe.
    cv2.setNumThreads(0)


def build_dataloader(images, names, imgsz, batch, augment: bool, hyp: dict = None, workers: int = 0,
                     shuffle: bool = None, seed: int = 0, rank: int = 0, world_size: int = 1,
                     cache_dir=None, cache="none") -> DataLoader:
    """A DataLoader over ``images`` yielding batch dicts; ``loader.dataset`` is the YoloDataset.

    augment=True: mosaic + affine + HSV + flips (train); False: letterbox only (val). ``shuffle``
    defaults to ``augment``. With world_size > 1 each rank reads its DistributedSampler share. ``cache``
    (auto | ram | none) keeps the decoded images in RAM (gnv2.datasets.image_cache).
    """
    dataset = YoloDataset(images, names, imgsz=imgsz, augment=augment, hyp=hyp, seed=seed, cache_dir=cache_dir,
                          cache=cache, cache_copies=world_size)
    shuffle = augment if shuffle is None else shuffle
    if world_size > 1:
        base = DistributedSampler(dataset, num_replicas=world_size, rank=rank, shuffle=shuffle, seed=seed)
    else:
        base = ShuffleSampler(len(dataset), shuffle, seed)
    workers = max(0, min(int(workers), os.cpu_count() or 1, batch))
    return DataLoader(
        dataset,
        batch_size=batch,
        sampler=EpochSampler(base, dataset),
        num_workers=workers,
        collate_fn=collate,
        persistent_workers=workers > 0,
        worker_init_fn=_init_worker if workers > 0 else None,
        generator=torch.Generator().manual_seed(seed),
        drop_last=False,
    )
