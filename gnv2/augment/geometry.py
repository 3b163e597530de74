"""Geometric ops on (image, boxes): letterbox, random affine/perspective, flips, box filtering.

Boxes are (N, 4) float32 xyxy in pixels of the image they travel with. Every op transforms all boxes
at once with array maths (no per-box Python loop), so the train pipeline stays fast.
"""

import cv2
import numpy as np

from gnv2.utils.boxes import clip_boxes

PAD_VALUE = 114  # the grey that YOLO users expect for padding and borders


def resize_long_side(image, size: int, interpolation=cv2.INTER_LINEAR):
    """Resize so that the longer side is ``size``; returns (image, ratio). A no-op when it already is."""
    h, w = image.shape[:2]
    r = size / max(h, w)
    if r != 1.0:
        new = (max(1, round(w * r)), max(1, round(h * r)))
        image = cv2.resize(image, new, interpolation=interpolation)
    return image, r


def letterbox_pads(hw, size: int):
    """(left, top, right, bottom) padding that centres an (h, w) image in a ``size`` square."""
    h, w = hw
    left, top = (size - w) // 2, (size - h) // 2
    return left, top, size - w - left, size - h - top


def letterbox(image, boxes, size: int, pad_value: int = PAD_VALUE):
    """Fit ``image`` into a ``size`` x ``size`` square keeping its aspect ratio, padding centred.

    Returns (image, boxes, ratio, (padw, padh)) where a letterboxed point p maps back to the input as
    ``(p - pad) / ratio``: the ``ratio_pad`` that evaluation needs to score in original pixels.
    """
    image, r = resize_long_side(image, size)
    left, top, right, bottom = letterbox_pads(image.shape[:2], size)
    if top or bottom or left or right:
        image = cv2.copyMakeBorder(image, top, bottom, left, right, cv2.BORDER_CONSTANT,
                                   value=(pad_value,) * 3)
    boxes = boxes * np.float32(r) + np.array([left, top, left, top], np.float32)
    return image, boxes.astype(np.float32), r, (float(left), float(top))


def affine_matrix(rng, in_wh, out_wh, degrees, translate, scale, shear, perspective):
    """Draw a random 3x3 warp: centre, perspective, rotate+scale, shear, then translate into the output.

    Returns (M, s) where ``s`` is the drawn isotropic scale (the box filter compares areas against it).
    """
    w, h = in_wh
    out_w, out_h = out_wh
    centre = np.array([[1, 0, -w / 2], [0, 1, -h / 2], [0, 0, 1]], np.float64)
    persp = np.eye(3)
    persp[2, 0], persp[2, 1] = rng.uniform(-perspective, perspective, 2)
    angle = rng.uniform(-degrees, degrees)
    s = rng.uniform(1 - scale, 1 + scale)
    rot = np.eye(3)
    rot[:2] = cv2.getRotationMatrix2D(angle=angle, center=(0, 0), scale=s)
    shr = np.eye(3)
    shr[0, 1], shr[1, 0] = np.tan(np.radians(rng.uniform(-shear, shear, 2)))
    move = np.eye(3)
    move[0, 2] = rng.uniform(0.5 - translate, 0.5 + translate) * out_w
    move[1, 2] = rng.uniform(0.5 - translate, 0.5 + translate) * out_h
    return move @ shr @ rot @ persp @ centre, s


def warp_image(image, matrix, out_wh, pad_value: int = PAD_VALUE):
    """Apply a 3x3 warp (affine when its last row is [0, 0, 1], perspective otherwise)."""
    border = (pad_value,) * 3
    if np.allclose(matrix[2], [0, 0, 1]):
        return cv2.warpAffine(image, matrix[:2], out_wh, flags=cv2.INTER_LINEAR, borderValue=border)
    return cv2.warpPerspective(image, matrix, out_wh, flags=cv2.INTER_LINEAR, borderValue=border)


def warp_boxes(boxes, matrix, out_wh):
    """Transform the four corners of every box and take their enclosing box, clipped to the output."""
    n = len(boxes)
    if n == 0:
        return boxes.reshape(0, 4).astype(np.float32)
    corners = np.ones((n * 4, 3), np.float64)
    corners[:, :2] = boxes[:, [0, 1, 2, 3, 2, 1, 0, 3]].reshape(n * 4, 2)
    moved = corners @ matrix.T
    xy = (moved[:, :2] / moved[:, 2:3]).reshape(n, 8)
    xs, ys = xy[:, 0::2], xy[:, 1::2]
    out = np.stack([xs.min(1), ys.min(1), xs.max(1), ys.max(1)], 1)
    return clip_boxes(out, out_wh[::-1]).astype(np.float32)


def box_candidates(before, after, scale=1.0, min_side=2.0, min_area_ratio=0.1, max_aspect=100.0):
    """Mask of boxes still worth training on after a warp: not a sliver, not mostly cut away."""
    w0, h0 = before[:, 2] - before[:, 0], before[:, 3] - before[:, 1]
    w1, h1 = after[:, 2] - after[:, 0], after[:, 3] - after[:, 1]
    eps = 1e-16
    aspect = np.maximum(w1 / (h1 + eps), h1 / (w1 + eps))
    area_ratio = (w1 * h1) / (w0 * h0 * scale * scale + eps)
    return (w1 > min_side) & (h1 > min_side) & (area_ratio > min_area_ratio) & (aspect < max_aspect)


def draw_affine(rng, in_wh, out_size: int, hyp: dict):
    """``affine_matrix`` with the ranges of ``hyp``, for an ``in_wh`` picture warped to ``out_size`` square."""
    return affine_matrix(rng, in_wh, (out_size, out_size), hyp["degrees"], hyp["translate"], hyp["scale"],
                         hyp["shear"], hyp["perspective"])


def apply_affine(image, boxes, classes, matrix, s, out_size: int, offset=(0, 0)):
    """Warp with a drawn ``matrix``; drop boxes that lose out (``box_candidates`` against scale ``s``).

    ``offset`` is where ``image`` sits in the picture the matrix was drawn for (boxes are in that
    picture's pixels): a mosaic passes only the part of its canvas the warp reads, a letterbox its
    unpadded image. The paste or pad is folded into the one warp; outside ``image`` is the pad grey,
    as it was on the whole picture.
    """
    out_wh = (out_size, out_size)
    shift = np.array([[1, 0, offset[0]], [0, 1, offset[1]], [0, 0, 1]], np.float64)
    image = warp_image(image, matrix @ shift if any(offset) else matrix, out_wh)
    new_boxes = warp_boxes(boxes, matrix, out_wh)
    keep = box_candidates(boxes, new_boxes, scale=s)
    return image, new_boxes[keep], classes[keep]


def random_affine(image, boxes, classes, rng, out_size: int, hyp: dict):
    """Warp ``image`` (any size) to ``out_size`` square with a random affine; drop boxes that lose out."""
    h, w = image.shape[:2]
    matrix, s = draw_affine(rng, (w, h), out_size, hyp)
    return apply_affine(image, boxes, classes, matrix, s, out_size)


def source_window(matrix, out_wh, in_wh, margin: int = 2):
    """(x1, y1, x2, y2): the integer window of an ``in_wh`` picture that warping by ``matrix`` reads.

    The output's corners mapped back, plus ``margin`` pixels for the interpolation; the whole picture
    when the inverse is not finite or a corner falls behind the perspective horizon.
    """
    w, h = in_wh
    out_w, out_h = out_wh
    corners = np.array([[0, 0, 1], [out_w, 0, 1], [0, out_h, 1], [out_w, out_h, 1]], np.float64)
    try:
        back = corners @ np.linalg.inv(matrix).T
    except np.linalg.LinAlgError:  # a degenerate draw (scale 0): OpenCV decides what it reads
        return 0, 0, w, h
    if not np.all(np.isfinite(back)) or np.any(back[:, 2] <= 1e-9):
        return 0, 0, w, h
    xy = back[:, :2] / back[:, 2:3]
    x1, y1 = np.floor(xy.min(0)).astype(int) - margin
    x2, y2 = np.ceil(xy.max(0)).astype(int) + margin
    x1, y1, x2, y2 = max(x1, 0), max(y1, 0), min(x2, w), min(y2, h)
    return (x1, y1, x2, y2) if x2 > x1 and y2 > y1 else (0, 0, 1, 1)


def flip_lr(image, boxes):
    """Mirror left-right; x1' = W - x2 and x2' = W - x1."""
    w = image.shape[1]
    out = boxes.copy()
    out[:, 0], out[:, 2] = w - boxes[:, 2], w - boxes[:, 0]
    return cv2.flip(image, 1), out  # 15x faster than a contiguous copy of image[:, ::-1], same bytes


def flip_ud(image, boxes):
    """Mirror top-bottom."""
    h = image.shape[0]
    out = boxes.copy()
    out[:, 1], out[:, 3] = h - boxes[:, 3], h - boxes[:, 1]
    return cv2.flip(image, 0), out
