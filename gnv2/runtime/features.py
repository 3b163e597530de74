"""The dynamic-feature filter made visible: ORB keypoints of a frame split into kept and dropped by the
same rectangles ``dynamic_mask`` sets (``filter_keypoints``), for ``gnv2 predict --features orb``.

A visual-SLAM front end (ORB-SLAM2 and kin) tracks ORB corners; the paper's filter drops those on
people and cows, which move and would corrupt the map. Drawing the kept points green and the dropped
ones red beside the boxes is the picture people judge the filter by; the counts go into the per-frame
record so a run can be checked without looking.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from gnv2.runtime.classes import DYNAMIC_CLASSES, mask_classes
from gnv2.runtime.detector import dynamic_mask, filter_keypoints
from gnv2.utils.errors import UserError

FEATURE_KINDS = ("orb",)
KEPT_BGR, DROPPED_BGR = (0, 255, 0), (0, 0, 255)


@dataclass
class KeypointSplit:
    """(N, 2) keypoints (x, y) in frame pixels and the filter's verdict on each (True = kept)."""

    kind: str
    points: np.ndarray
    keep: np.ndarray
    mask: np.ndarray  # uint8 (H, W), 255 where features are rejected

    @property
    def kept(self):
        return int(self.keep.sum())

    @property
    def dropped(self):
        return int(len(self.keep) - self.keep.sum())

    def to_record(self):
        return {"detector": self.kind, "keypoints": int(len(self.points)), "kept": self.kept, "dropped": self.dropped}


class KeypointFilter:
    """Callable (frame, detections) -> KeypointSplit; ORB with ``n`` features, the paper's dynamic classes."""

    def __init__(self, names, kind="orb", n=1000, classes=DYNAMIC_CLASSES, dilate=8):
        if kind not in FEATURE_KINDS:
            raise UserError(f"--features {kind!r}: choose one of {', '.join(FEATURE_KINDS)}")
        if int(n) < 1:
            raise UserError(f"--nfeatures must be >= 1, got {n}")
        # named classes the model lacks: an error; default ones: a warning, nothing masked for them
        self.kind, self.classes, self.dilate = kind, mask_classes(classes, names), int(dilate)
        self.orb = cv2.ORB_create(nfeatures=int(n))

    def detect(self, frame):
        """(N, 2) float32 keypoint positions of a BGR frame."""
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
        keypoints = self.orb.detect(gray, None)
        return np.array([kp.pt for kp in keypoints], np.float32).reshape(-1, 2)

    def __call__(self, frame, detections):
        points = self.detect(frame)
        keep = filter_keypoints(points, detections, self.classes, self.dilate)
        return KeypointSplit(self.kind, points, keep, dynamic_mask(detections, frame.shape, self.classes, self.dilate))


def shade_mask(img, mask, alpha=0.25):
    """``img`` with the rejected region tinted red (in place; returned)."""
    region = mask > 0
    img[region] = (img[region] * (1 - alpha) + np.array(DROPPED_BGR) * alpha).astype(np.uint8)
    return img


def draw_keypoints(img, split):
    """Kept points green, dropped red (drawn last, so each dropped point's centre pixel is red), with a legend."""
    thick = max(1, round(sum(img.shape[:2]) / 600))
    legend = f"{split.kind.upper()}: {split.kept} kept, {split.dropped} dropped"
    scale, weight = 0.4 * thick, max(1, thick - 1)
    (tw, th), base = cv2.getTextSize(legend, cv2.FONT_HERSHEY_SIMPLEX, scale, weight)
    cv2.rectangle(img, (0, 0), (tw + 8, th + base + 8), (0, 0, 0), -1)
    cv2.putText(img, legend, (4, th + 4), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), weight, cv2.LINE_AA)
    radius = 1 + thick
    for keep, colour in ((True, KEPT_BGR), (False, DROPPED_BGR)):
        for x, y in split.points[split.keep == keep]:
            cv2.circle(img, (int(x), int(y)), radius, colour, -1)
    return img
