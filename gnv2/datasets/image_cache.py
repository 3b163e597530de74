"""Decoded images kept in RAM: decode each file once per run instead of once per use.

A mosaic sample reads four images, so an epoch decodes every JPEG about four times; on a small machine
the dataloader workers doing that take cores from the training step itself. Here every image is decoded
and resized to the training size once, by a thread pool in the main process (OpenCV's decoder releases
the GIL), before the workers start: forked workers then share the arrays copy-on-write. The arrays are
read-only so that no augmentation can change a cached image in place.

``cache: auto`` caches when the resized images take at most a quarter of the memory the system reports
available, ``ram`` always, ``none`` never.
"""

import logging
import os
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from tqdm import tqdm

LOG = logging.getLogger("gnv2.datasets")
MODES = ("auto", "ram", "none")
AUTO_FRACTION = 0.25  # of MemAvailable that ``auto`` may use


def resized_bytes(shapes, imgsz: int) -> int:
    """Bytes of all images resized to long side ``imgsz`` (uint8, 3 channels); shapes are (h, w)."""
    total = 0
    for h, w in shapes:
        r = imgsz / max(int(h), int(w))
        total += max(1, round(int(h) * r)) * max(1, round(int(w) * r)) * 3
    return total


def available_bytes():
    """MemAvailable from /proc/meminfo, or None where the system does not say."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def wants_cache(mode, need: int, copies: int = 1) -> bool:
    """Whether to cache ``need`` bytes (``copies`` processes, e.g. DDP ranks, each hold their own)."""
    mode = "none" if mode in (None, False) else ("ram" if mode is True else str(mode).lower())
    if mode not in MODES:
        raise ValueError(f"cache: {mode!r} is not one of {', '.join(MODES)}")
    if mode != "auto":
        return mode == "ram"
    free = available_bytes()
    return free is not None and need * max(int(copies), 1) <= AUTO_FRACTION * free


def fill_cache(load, n: int, threads=None, desc="caching images", progress=True) -> list:
    """``[load(i) for i in range(n)]`` on a thread pool, each array made read-only."""
    threads = threads or min(8, os.cpu_count() or 1)

    def one(i):
        image = load(i)
        image.flags.writeable = False
        return image

    with ThreadPoolExecutor(threads) as pool:
        return list(tqdm(pool.map(one, range(n)), total=n, desc=desc, leave=False, disable=not progress,
                         dynamic_ncols=True))


class DecodeMemo:
    """The last ``capacity`` images this process decoded, for when the whole set is not cached.

    A mosaic reads four images per sample, so without a cache an epoch decodes each file about four
    times; a worker that keeps the images it decoded lately (the reference keeps such a buffer too)
    decodes a file again only once it has dropped out. Which images a sample uses never depends on the
    memo, so batches stay the same with any worker count; only the time to make them changes.
    """

    def __init__(self, capacity: int):
        self.capacity, self.items = int(capacity), OrderedDict()

    def get(self, index: int, decode):
        """``decode(index)``, or the read-only array kept from an earlier call."""
        image = self.items.get(index)
        if image is not None:
            self.items.move_to_end(index)
            return image
        image = decode(index)
        if self.capacity > 0:
            image.flags.writeable = False
            self.items[index] = image
            if len(self.items) > self.capacity:
                self.items.popitem(last=False)
        return image


def memo_capacity(want: int, image_bytes: int, processes: int = 1) -> int:
    """``want`` images per process, fewer when ``processes`` such memos would take more than the
    share of available memory that ``cache: auto`` may use."""
    free = available_bytes()
    if free is None:
        return int(want)
    return max(0, min(int(want), int(AUTO_FRACTION * free / (max(processes, 1) * max(image_bytes, 1)))))
