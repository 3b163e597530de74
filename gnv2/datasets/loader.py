"""DataLoader assembly: deterministic per-epoch order (single process or DDP), collate to the batch contract."""

import functools
import os

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader, DistributedSampler, Sampler

from gnv2.datasets.batch_pool import BUFFER_KEY, BatchPool, batch_tensor
from gnv2.datasets.dataset import YoloDataset

PREFETCH = 2  # batches each worker keeps ready (torch's default)
MEMO_BATCHES = 8  # decoded images a process keeps without the image cache, in batches (see DecodeMemo)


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


def collate(items, pool: BatchPool = None):
    """Stack items into the batch contract: images uint8 (B,3,S,S) RGB, targets (M,6) [i, cls, xyxy].

    Each BGR HxWx3 image is copied once, straight into its RGB planes of the batch tensor; in a worker
    that tensor is shared memory, one of ``pool``'s reused buffers when one is free.
    """
    h, w = items[0]["image"].shape[:2]
    shape = (len(items), 3, h, w)
    images, slot, generation = pool.acquire(shape) if pool is not None else (batch_tensor(shape), -1, 0)
    planes = images.numpy()
    for k, it in enumerate(items):
        image = it["image"]
        if image.shape != (h, w, 3) or image.dtype != np.uint8:  # cv2.split would write elsewhere
            raise ValueError(f"batch item {k}: image {image.shape} {image.dtype}, expected ({h}, {w}, 3) uint8")
        cv2.split(image, [planes[k, 2], planes[k, 1], planes[k, 0]])
    counts = [len(it["classes"]) for it in items]
    index = np.repeat(np.arange(len(items), dtype=np.float32), counts)
    classes = np.concatenate([it["classes"] for it in items]).astype(np.float32)
    boxes = np.concatenate([it["boxes"] for it in items]).reshape(-1, 4).astype(np.float32)
    targets = np.concatenate([index[:, None], classes[:, None], boxes], 1)
    batch = {
        "images": images,
        "targets": torch.from_numpy(targets),
        "paths": [it["path"] for it in items],
        "orig_shapes": [it["orig_shape"] for it in items],
        "ratio_pad": [it["ratio_pad"] for it in items],
    }
    if slot >= 0:
        batch[BUFFER_KEY] = (slot, generation)  # taken off again by BatchPool.watch in the main process
    return batch


class PooledDataLoader(DataLoader):
    """A DataLoader whose workers refill their batch buffers once the main process drops a batch
    (gnv2.datasets.batch_pool); without a pool, torch's DataLoader unchanged."""

    def __init__(self, *args, pool: BatchPool = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.pool = pool

    def __iter__(self):
        batches = super().__iter__()
        return batches if self.pool is None else self.pool.watch(batches)


def _init_worker(_worker_id):
    # Each worker is one process on one core: OpenCV's own thread pool would only oversubscribe.
    cv2.setNumThreads(0)


def build_dataloader(images, names, imgsz, batch, augment: bool, hyp: dict = None, workers: int = 0,
                     shuffle: bool = None, seed: int = 0, rank: int = 0, world_size: int = 1,
                     cache_dir=None, cache="none", fraction=1.0) -> DataLoader:
    """A DataLoader over ``images`` yielding batch dicts; ``loader.dataset`` is the YoloDataset.

    augment=True: mosaic + affine + HSV + flips (train); False: letterbox only (val). ``shuffle``
    defaults to ``augment``. With world_size > 1 each rank reads its DistributedSampler share. ``cache``
    (auto | ram | none) keeps the decoded images in RAM (gnv2.datasets.image_cache); ``fraction`` keeps the
    first share of the usable images (at least one).
    """
    workers = max(0, min(int(workers), os.cpu_count() or 1, batch))
    # a mosaic reads 4 images per sample: without the cache each process keeps its last 8 batches' decodes
    dataset = YoloDataset(images, names, imgsz=imgsz, augment=augment, hyp=hyp, seed=seed, cache_dir=cache_dir,
                          cache=cache, cache_copies=world_size, memo_images=MEMO_BATCHES * batch if augment else 0,
                          memo_copies=world_size * max(workers, 1), fraction=fraction)
    shuffle = augment if shuffle is None else shuffle
    if world_size > 1:
        base = DistributedSampler(dataset, num_replicas=world_size, rank=rank, shuffle=shuffle, seed=seed)
    else:
        base = ShuffleSampler(len(dataset), shuffle, seed)
    # each worker: the batch the main process holds, PREFETCH queued, the one it builds, one spare
    pool = BatchPool(workers, PREFETCH + 2) if workers > 0 else None
    return PooledDataLoader(
        dataset,
        pool=pool,
        batch_size=batch,
        sampler=EpochSampler(base, dataset),
        num_workers=workers,
        prefetch_factor=PREFETCH if workers > 0 else None,
        collate_fn=functools.partial(collate, pool=pool) if pool else collate,
        persistent_workers=workers > 0,
        worker_init_fn=_init_worker if workers > 0 else None,
        generator=torch.Generator().manual_seed(seed),
        drop_last=False,
    )
