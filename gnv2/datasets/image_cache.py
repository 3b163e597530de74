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
