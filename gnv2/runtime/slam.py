"""What a SLAM tracker needs from detections: the regions whose features belong to moving people and cows.

``dynamic_mask`` and ``filter_keypoints`` use the same integer rectangles, so a keypoint at (x, y) is
dropped exactly when its pixel is set in the mask.
"""

import numpy as np

from gnv2.utils.errors import UserError

DYNAMIC_CLASSES = ("person", "cow")


def class_filter(detections, classes):
    """Boolean (N,) mask of detections whose class is in ``classes`` (names or indices; None = all).

    Names the model does not know are skipped (the default ("person", "cow") must work for any model),
    but asking only for unknown names is a mistake worth an error, not an always-empty mask.
    """
    if classes is None:
        return np.ones(len(detections), bool)
    wanted, unknown = set(), []
    for c in ([classes] if isinstance(classes, (str, int)) else classes):
        if isinstance(c, str):
            if c in detections.names:
                wanted.add(detections.names.index(c))
            else:
                unknown.append(c)
        else:
            wanted.add(int(c))
    if not wanted and unknown:
        raise UserError(f"classes {unknown} are not among the model's classes {detections.names}")
    return np.isin(detections.classes, sorted(wanted))


def reject_rects(detections, classes=DYNAMIC_CLASSES, dilate=8):
    """(K, 4) int half-open pixel rectangles [x1, y1, x2, y2) of the chosen boxes grown by ``dilate`` px.

    Pixel (i, j) covers [i, i+1) x [j, j+1), the convention of xyxy boxes, so the rectangle is the set
    of pixels the grown box touches.
    """
    boxes = detections.boxes[class_filter(detections, classes)].astype(np.float64).reshape(-1, 4)
    d = float(dilate)
    lo = np.floor(boxes[:, :2] - d)
    hi = np.ceil(boxes[:, 2:] + d)
    return np.concatenate([lo, hi], 1).astype(np.int64)


def dynamic_mask(detections, frame_shape, classes=DYNAMIC_CLASSES, dilate=8):
    """uint8 (H, W) mask, 255 where features must be rejected (people, cows), 0 elsewhere.

    OpenCV detectors take the opposite convention (non-zero = search here): pass ``255 - mask``.
    """
    h, w = frame_shape[:2]
    mask = np.zeros((h, w), np.uint8)
    for x1, y1, x2, y2 in reject_rects(detections, classes, dilate):
        mask[max(y1, 0):max(min(y2, h), 0), max(x1, 0):max(min(x2, w), 0)] = 255
    return mask


def filter_keypoints(points, detections, classes=DYNAMIC_CLASSES, dilate=8):
    """Boolean keep-array for (N, 2) keypoints (x, y): False inside the same rectangles ``dynamic_mask`` sets.

    A keypoint at (x, y) lies in pixel (floor x, floor y); it is kept iff that pixel is 0 in the mask
    (for points inside the frame; points outside it are judged against the unclipped rectangles).
    """
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    rects = reject_rects(detections, classes, dilate)
    if len(pts) == 0 or len(rects) == 0:
        return np.ones(len(pts), bool)
    px, py = np.floor(pts[:, :1]), np.floor(pts[:, 1:])
    inside = (px >= rects[:, 0]) & (px < rects[:, 2]) & (py >= rects[:, 1]) & (py < rects[:, 3])  # (N, K)
    return ~inside.any(1)
