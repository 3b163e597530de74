"""Frames for parity checks and INT8 calibration (``gnv2.runtime.detector.preprocess`` letterboxes them).

Parity and calibration prefer real photographs: ``../shared/data/coco256`` when it is there, otherwise
the images of the user's ``--data``, and only then synthetic frames (so an export never fails for want
of data, but says which kind it checked on).
"""

from pathlib import Path

import numpy as np

from gnv2.datasets.config import images_in
from gnv2.datasets.imageio import read_bgr


def shared_coco256():
    """../shared/data/coco256/images next to the repository (or the working directory), if present."""
    repo = Path(__file__).resolve().parents[2]
    for root in (repo / ".." / "shared", Path.cwd() / ".." / "shared"):
        images = root / "data" / "coco256" / "images"
        if images.is_dir():
            return images.resolve()
    return None


def data_images(data):
    """Image paths of a data YAML (its val split, else train), for calibration on the user's own data."""
    from gnv2.datasets import load_data_config

    cfg = load_data_config(data)
    return list(cfg.get("val") or cfg.get("train") or [])


def spread(paths, n):
    """``n`` paths evenly spread over ``paths`` (deterministic; covers both coco256 splits)."""
    if n >= len(paths):
        return list(paths)
    idx = np.linspace(0, len(paths) - 1, n).round().astype(int)
    return [paths[i] for i in idx]


def synthetic_frames(n, shape=(480, 640), seed=0):
    """Textured frames with a few bright rectangles: enough structure to exercise every layer."""
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(n):
        img = rng.integers(0, 96, size=(*shape, 3), dtype=np.uint8)
        for _ in range(rng.integers(2, 6)):
            x1, y1 = rng.integers(0, shape[1] - 40), rng.integers(0, shape[0] - 40)
            w, h = rng.integers(20, shape[1] // 3), rng.integers(20, shape[0] // 3)
            img[y1:y1 + h, x1:x1 + w] = rng.integers(96, 256, size=3, dtype=np.uint8)
        frames.append(img)
    return frames


def sample_frames(n, data=None, prefer_shared=True):
    """(list of ``n`` BGR frames at most, source label): coco256, else ``data``'s images, else synthetic."""
    sources = []
    if prefer_shared and shared_coco256() is not None:
        sources.append(("coco256", lambda: images_in(shared_coco256())))
    if data is not None:
        sources.append((str(data), lambda: data_images(data)))
    for label, paths_of in sources:
        paths = paths_of()
        if paths:
            return [read_bgr(p) for p in spread(paths, n)], label
    return synthetic_frames(n), "synthetic"

