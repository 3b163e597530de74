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


def mosaic4(tiles, size: int, centre, pad_value: int = PAD_VALUE):
    """Paste four (image, boxes, classes) tiles around ``centre`` on a 2S canvas.

    Tiles are expected resized to long side S. Boxes are shifted by each tile's offset and clipped
    to the canvas (a tile is only ever cut by the canvas edge, so that clip is exact).
    Returns (canvas, boxes, classes).
    """
    canvas_size = 2 * size
    xc, yc = centre
    canvas = np.full((canvas_size, canvas_size, 3), pad_value, np.uint8)
    all_boxes, all_classes = [], []
    for quadrant, (image, boxes, classes) in enumerate(tiles):
        h, w = image.shape[:2]
        (x1, y1, x2, y2), (sx1, sy1, sx2, sy2) = _tile_windows(h, w, xc, yc, quadrant, canvas_size)
        canvas[y1:y2, x1:x2] = image[sy1:sy2, sx1:sx2]
        offset = np.array([x1 - sx1, y1 - sy1, x1 - sx1, y1 - sy1], np.float32)
        all_boxes.append(boxes + offset)
        all_classes.append(classes)
    boxes = clip_boxes(np.concatenate(all_boxes).reshape(-1, 4), (canvas_size, canvas_size))
    return canvas, boxes.astype(np.float32), np.concatenate(all_classes).astype(np.int64)
