"""The online train-time pipeline: mosaic -> random affine -> (mixup) -> HSV -> flips; letterbox for val.

The pipeline knows nothing about files: it is handed ``load(index) -> (image, boxes, classes)`` that
returns a BGR image resized to long side S with its xyxy pixel boxes, and an RNG that the caller seeds
per sample, so the same (seed, epoch, index) always gives the same output whatever process runs it.
"""

import numpy as np

from gnv2.augment.color import augment_hsv, hsv_gains
from gnv2.augment.geometry import apply_affine, draw_affine, flip_lr, flip_ud, letterbox, letterbox_pads, \
    resize_long_side, source_window
from gnv2.augment.mosaic import mosaic_centre, mosaic_layout, paste_tiles
from gnv2.utils.defaults import load_defaults


def resolve_hyp(hyp=None) -> dict:
    """configs/train/default.yaml with the set (not None) entries of ``hyp`` on top."""
    return dict(load_defaults(), **{k: v for k, v in (hyp or {}).items() if v is not None})


def mosaic_sample(load, index, n, rng, size, hyp):
    """Mosaic of ``index`` and three random others, warped to S x S.

    The warp is drawn first so that only the window of the 2S canvas it reads is pasted (a third of the
    canvas on average), and the paste offset is folded into that one warp.
    """
    others = rng.integers(0, n, 3)
    tiles = [load(int(j)) for j in (index, *others)]
    windows, boxes, classes = mosaic_layout(tiles, size, mosaic_centre(rng, size))
    canvas_wh = (2 * size, 2 * size)
    matrix, s = draw_affine(rng, canvas_wh, size, hyp)
    region = source_window(matrix, (size, size), canvas_wh)
    return apply_affine(paste_tiles(tiles, windows, region), boxes, classes, matrix, s, size, offset=region[:2])


def single_sample(load, index, rng, size, hyp):
    """One image, letterboxed to S x S, then warped (the path once mosaic is closed): the padding is
    folded into the warp rather than painted first."""
    image, boxes, classes = load(index)
    image, r = resize_long_side(image, size)
    left, top, _, _ = letterbox_pads(image.shape[:2], size)
    boxes = boxes * np.float32(r) + np.array([left, top, left, top], np.float32)
    matrix, s = draw_affine(rng, (size, size), size, hyp)
    return apply_affine(image, boxes, classes, matrix, s, size, offset=(left, top))


def geometric_sample(load, index, n, rng, size, hyp, mosaic: bool):
    use_mosaic = mosaic and rng.random() < hyp["mosaic"]
    if use_mosaic:
        return mosaic_sample(load, index, n, rng, size, hyp)
    return single_sample(load, index, rng, size, hyp)


def mixup(a, b, rng):
    """Blend two samples (ratio ~ Beta(32, 32), i.e. close to half) and keep both label sets."""
    r = rng.beta(32.0, 32.0)
    image = (a[0].astype(np.float32) * r + b[0].astype(np.float32) * (1 - r)).astype(np.uint8)
    return image, np.concatenate([a[1], b[1]]), np.concatenate([a[2], b[2]])


def train_sample(load, index, n, rng, size, hyp, mosaic=True):
    """One augmented S x S training sample: (image BGR uint8, boxes (N,4) xyxy px, classes (N,))."""
    image, boxes, classes = geometric_sample(load, index, n, rng, size, hyp, mosaic)
    if hyp["mixup"] > 0 and rng.random() < hyp["mixup"]:
        other = geometric_sample(load, int(rng.integers(0, n)), n, rng, size, hyp, mosaic)
        image, boxes, classes = mixup((image, boxes, classes), other, rng)
    image = augment_hsv(image, hsv_gains(rng, hyp["hsv_h"], hyp["hsv_s"], hyp["hsv_v"]), inplace=True)
    if rng.random() < hyp["fliplr"]:
        image, boxes = flip_lr(image, boxes)
    if rng.random() < hyp["flipud"]:
        image, boxes = flip_ud(image, boxes)
    return image, boxes, classes


def val_sample(load, index, size):
    """Letterbox only. Returns (image, boxes, classes, (ratio, (padw, padh))) relative to ``load``'s image."""
    image, boxes, classes = load(index)
    image, boxes, r, pad = letterbox(image, boxes, size)
    return image, boxes, classes, (r, pad)
