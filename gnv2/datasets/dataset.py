"""The detection dataset: checked samples in, augmented (train) or letterboxed (val) items out.

Each item's randomness comes from an RNG seeded with (seed, epoch, index), so an item is the same
whichever worker builds it and however many workers there are: two runs with one seed see the same
batches. The epoch and the mosaic switch travel with the index from the sampler (see ``EpochSampler``)
because persistent workers hold their own copy of the dataset and never see later attribute changes.
"""

import logging

import numpy as np
from torch.utils.data import Dataset

from gnv2.augment.geometry import resize_long_side
from gnv2.augment.pipeline import resolve_hyp, train_sample, val_sample
from gnv2.datasets.cache import default_cache_file, index_samples
from gnv2.datasets.image_cache import DecodeMemo, fill_cache, memo_capacity, resized_bytes, wants_cache
from gnv2.datasets.imageio import ImageDecodeError, jpeg_reduce_factor, read_image
from gnv2.utils.errors import DataError

LOG = logging.getLogger("gnv2.datasets")
IDENTITY_RATIO_PAD = ((1.0, 1.0), (0.0, 0.0))


def _warn_skipped(records):
    """One warning line per unusable file, then the count; returns [(file, reason), ...]."""
    skipped = []
    for r in records:
        if r.ok:
            continue
        first = r.problems[0]
        more = f" (+{len(r.problems) - 1} more)" if len(r.problems) > 1 else ""
        reason = (first.reason if first.file == r.image else str(first)) + more
        LOG.warning("skipping %s: %s", r.image, reason)
        skipped.append((r.image, reason))
    if skipped:
        LOG.warning("skipped %d of %d images (run `gnv2 data check` for every problem)", len(skipped), len(records))
    return skipped


class YoloDataset(Dataset):
    """Images of a YOLO-layout split with their labels; items follow the dataset-item contract."""

    def __init__(self, images, names, imgsz, augment=False, hyp=None, seed=0, cache_dir=None,
                 check_workers=None, cache="none", cache_copies=1, memo_images=0, memo_copies=1, fraction=1.0):
        images = list(images)
        if not images:
            raise DataError("no images given to the dataset")
        self.names = list(names)
        self.imgsz = int(imgsz)
        self.augment = bool(augment)
        self.hyp = resolve_hyp(hyp)
        self.seed = int(seed)
        records, self.n_checked = index_samples(images, len(self.names), default_cache_file(images, cache_dir),
                                                check_workers)
        self.skipped = _warn_skipped(records)
        good = [r for r in records if r.ok]
        if not good:
            raise DataError(f"none of the {len(records)} images is usable; run `gnv2 data check`")
        self.available = len(good)
        good = good[:max(1, round(len(good) * float(fraction)))]  # the first ones, in the set's order (the reference's)
        self.files = [r.image for r in good]
        self.shapes = np.array([r.shape for r in good], np.int64).reshape(-1, 2)  # (h, w) originals
        self.labels = [r.rows for r in good]
        self.epoch = 0
        self.mosaic = self.augment and self.hyp["mosaic"] > 0
        self.skip_next = 0
        self.images = None  # decoded, resized images when cached (see gnv2.datasets.image_cache)
        if wants_cache(cache, resized_bytes(self.shapes, self.imgsz), cache_copies):
            self.images = fill_cache(self.decode, len(self), desc=f"caching {len(self)} images")
        # without the cache: each process keeps its last ``memo_images`` decodes (memo_copies processes)
        want = 0 if self.images is not None else min(int(memo_images), len(self))
        self.memo = DecodeMemo(memo_capacity(want, self.imgsz * self.imgsz * 3, memo_copies) if want else 0)

    def __len__(self):
        return len(self.files)

    def set_epoch(self, epoch: int, skip: int = 0):
        """Select the epoch whose order and augmentation the next iteration yields.

        ``skip`` drops that many leading samples of this rank's order once (resuming mid-epoch).
        """
        self.epoch = int(epoch)
        self.skip_next = int(skip)

    def close_mosaic(self):
        """Turn mosaic off (YOLOv8's last ``close_mosaic`` epochs train on single letterboxed images)."""
        self.mosaic = False

    def decode(self, index: int):
        """Image ``index`` read from its file and resized to long side S."""
        try:
            image = read_image(self.files[index], reduce=jpeg_reduce_factor(self.shapes[index], self.imgsz))
        except ImageDecodeError as e:  # it passed the check, so the file changed under us
            raise DataError(f"{self.files[index]}: {e} (the file changed after it was indexed)") from None
        return resize_long_side(image, self.imgsz)[0]

    def load(self, index: int):
        """Image ``index`` resized to long side S (cached or decoded) with its boxes in those pixels:
        (image, boxes, classes). A cached or memoised image is read-only: augmentations make new arrays."""
        h0, w0 = self.shapes[index]
        image = self.images[index] if self.images is not None else self.memo.get(index, self.decode)
        r = self.imgsz / max(h0, w0)
        rows = self.labels[index]
        boxes = rows[:, 1:] * np.array([w0 * r, h0 * r, w0 * r, h0 * r], np.float32)
        return image, boxes.astype(np.float32), rows[:, 0].astype(np.int64)

    def __getitem__(self, key):
        index, epoch, mosaic = key if isinstance(key, tuple) else (key, self.epoch, self.mosaic)
        rng = np.random.default_rng([self.seed, int(epoch), int(index)])
        h0, w0 = (int(v) for v in self.shapes[index])
        if self.augment:
            image, boxes, classes = train_sample(self.load, index, len(self), rng, self.imgsz, self.hyp, mosaic)
            ratio_pad = IDENTITY_RATIO_PAD
        else:
            image, boxes, classes, (_, pad) = val_sample(self.load, index, self.imgsz)
            r = self.imgsz / max(h0, w0)
            ratio_pad = ((r, r), pad)
        return {"image": image, "boxes": boxes, "classes": classes, "path": self.files[index],
                "orig_shape": (h0, w0), "ratio_pad": ratio_pad}
