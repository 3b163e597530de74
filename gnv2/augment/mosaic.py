"""Four-image mosaic: tiles meet at a random centre on a 2S x 2S canvas (the affine then crops to S).

Why a mosaic: each training image then shows objects at four contexts and scales, and a batch of B
images carries the boxes of 4B, which is what makes small-batch YOLO training work.
"""

import numpy as np

from gnv2.augment.geometry import PAD_VALUE
from gnv2.utils.boxes import clip_boxes


def mosaic_centre(rng, size: int):
    """The point where the four tiles meet, uniform in the middle half of the 2S canvas."""
    return tuple(int(v) for v in rng.uniform(size * 0.5, size * 1.5, 2))


def _tile_windows(h, w, xc, yc, quadrant, canvas):
    """Canvas window and image window for one tile, anchored with a corner at (xc, yc)."""
    if quadrant == 0:  # top-left: the tile's bottom-right corner is the centre
        x1, y1, x2, y2 = max(xc - w, 0), max(yc - h, 0), xc, yc
        sx1, sy1 = w - (x2 - x1), h - (y2 - y1)
    elif quadrant == 1:  # top-right
        x1, y1, x2, y2 = xc, max(yc - h, 0), min(xc + w, canvas), yc
        sx1, sy1 = 0, h - (y2 - y1)
    elif quadrant == 2:  # bottom-left
        x1, y1, x2, y2 = max(xc - w, 0), yc, xc, min(yc + h, canvas)
        sx1, sy1 = w - (x2 - x1), 0
    else:  # bottom-right
        x1, y1, x2, y2 = xc, yc, min(xc + w, canvas), min(yc + h, canvas)
        sx1, sy1 = 0, 0
    return (x1, y1, x2, y2), (sx1, sy1, sx1 + (x2 - x1), sy1 + (y2 - y1))


def mosaic_layout(tiles, size: int, centre):
    """Where each tile goes: [(canvas window, image window), ...], and all boxes in canvas pixels.

    Tiles are expected resized to long side S. Boxes are shifted by each tile's offset and clipped
    to the 2S canvas (a tile is only ever cut by the canvas edge, so that clip is exact).
    Returns (windows, boxes, classes).
    """
    canvas_size = 2 * size
    xc, yc = centre
    windows, all_boxes, all_classes = [], [], []
    for quadrant, (image, boxes, classes) in enumerate(tiles):
        h, w = image.shape[:2]
        (x1, y1, x2, y2), (sx1, sy1, sx2, sy2) = _tile_windows(h, w, xc, yc, quadrant, canvas_size)
        windows.append(((x1, y1, x2, y2), (sx1, sy1, sx2, sy2)))
        offset = np.array([x1 - sx1, y1 - sy1, x1 - sx1, y1 - sy1], np.float32)
        all_boxes.append(boxes + offset)
        all_classes.append(classes)
    boxes = clip_boxes(np.concatenate(all_boxes).reshape(-1, 4), (canvas_size, canvas_size))
    return windows, boxes.astype(np.float32), np.concatenate(all_classes).astype(np.int64)


def paste_tiles(tiles, windows, region, pad_value: int = PAD_VALUE):
    """The ``region`` (x1, y1, x2, y2) of the mosaic canvas: only the tile pixels that fall inside it."""
    rx1, ry1, rx2, ry2 = region
    out = np.full((ry2 - ry1, rx2 - rx1, 3), pad_value, np.uint8)
    for (image, _, _), ((x1, y1, x2, y2), (sx1, sy1, _, _)) in zip(tiles, windows):
        ix1, iy1, ix2, iy2 = max(x1, rx1), max(y1, ry1), min(x2, rx2), min(y2, ry2)
        if ix2 > ix1 and iy2 > iy1:
            out[iy1 - ry1:iy2 - ry1, ix1 - rx1:ix2 - rx1] = image[sy1 + iy1 - y1:sy1 + iy2 - y1,
                                                                  sx1 + ix1 - x1:sx1 + ix2 - x1]
    return out


def mosaic4(tiles, size: int, centre, pad_value: int = PAD_VALUE):
    """Paste four (image, boxes, classes) tiles around ``centre`` on the whole 2S canvas.

    Returns (canvas, boxes, classes). The train pipeline pastes only the window its warp reads
    (``paste_tiles`` with ``geometry.source_window``); this full canvas is the picture that window is cut from.
    """
    windows, boxes, classes = mosaic_layout(tiles, size, centre)
    return paste_tiles(tiles, windows, (0, 0, 2 * size, 2 * size), pad_value), boxes, classes
