"""The deploy runtime a SLAM front end calls: frames in, people/cow boxes and a reject mask out.

``Detector(path)`` loads a model file once (ONNX, TensorRT engine, or a gnv2 ``.pt``) and maps each BGR
frame of any size to ``Detections`` in that frame's pixels (``preprocess``, the letterbox every runner and
parity check shares, then NMS unless the graph ends in it). ``dynamic_mask`` and ``filter_keypoints`` turn
detections into what a tracker needs, regions whose features belong to moving animals and people; both
use the same integer rectangles, so a keypoint is dropped exactly when its pixel is set in the mask.
``Detector.stream`` does both for every frame of a file, folder, camera, URL or pipeline (``sources``).
"""

from dataclasses import dataclass, field

import cv2
import numpy as np
import torch

from gnv2.augment.geometry import letterbox
from gnv2.runtime.backends import resolve_imgsz
from gnv2.runtime.loader import open_backend
from gnv2.runtime.nms import postprocess, split_by_image
from gnv2.runtime.sources import FrameReader
from gnv2.utils.boxes import scale_boxes
from gnv2.utils.checks import check_count, check_fraction
from gnv2.utils.errors import UserError

DYNAMIC_CLASSES = ("person", "cow")
DEFAULT_CONF = 0.25  # Detector's threshold for weights that carry no saved best-F1 confidence


@dataclass
class Detections:
    """Boxes (N, 4) xyxy in frame pixels, scores (N,), class indices (N,) and the model's class names."""

    boxes: np.ndarray
    scores: np.ndarray
    classes: np.ndarray
    names: list = field(default_factory=list)

    def __len__(self):
        return len(self.boxes)

    @property
    def labels(self):
        return [self.names[int(c)] for c in self.classes]

    def select(self, classes=None):
        """The detections of ``classes`` (names or indices; None keeps all)."""
        keep = class_filter(self, classes)
        return Detections(self.boxes[keep], self.scores[keep], self.classes[keep], self.names)

    def to_list(self):
        """JSON-ready rows: box, score, class index and name."""
        return [{"box": [round(float(v), 2) for v in b], "score": round(float(s), 4), "class": int(c),
                 "name": self.names[int(c)]} for b, s, c in zip(self.boxes, self.scores, self.classes)]

    @classmethod
    def from_array(cls, det, names):
        """From an (N, 6) [x1, y1, x2, y2, score, cls] array or tensor."""
        det = det.numpy() if isinstance(det, torch.Tensor) else np.asarray(det)
        det = det.reshape(-1, 6)
        return cls(det[:, :4].astype(np.float32), det[:, 4].astype(np.float32), det[:, 5].astype(np.int64),
                   list(names))


@dataclass
class StreamResult:
    """One frame of ``Detector.stream``: its index and name, the BGR frame, its detections, the dynamic
    mask (uint8 HxW, 255 = reject features there) and when it was read (``time.time()``)."""

    index: int
    name: str
    frame: np.ndarray
    detections: Detections
    mask: np.ndarray
    time: float


def default_conf(saved):
    """The threshold when none is given: the best-F1 confidence saved with the weights, else DEFAULT_CONF."""
    return float(saved or DEFAULT_CONF)


class Detector:
    """Load once, call per frame: ``det = Detector("gnv2.onnx"); dets = det(frame_bgr)``.

    NMS runs here unless the graph already ends in it (``gnv2 export --nms``); then ``conf`` can only
    raise the export's threshold and ``iou`` is the one baked into the graph. ``conf`` left out is the
    best-F1 confidence saved with the weights (a gnv2 .pt from training, or its export's metadata), else 0.25.
    """

    def __init__(self, path, conf=None, iou=0.7, max_det=300, threads=None, providers=None, imgsz=None):
        conf = None if conf is None else check_fraction(conf, "conf")
        self.iou = check_fraction(iou, "iou")
        self.max_det = check_count(max_det, "max_det", 1)
        threads = None if threads is None else check_count(threads, "threads", 1)
        self.backend = open_backend(path, threads=threads, providers=providers, imgsz=imgsz)
        self.meta = self.backend.meta
        self.conf = default_conf(self.meta.get("conf")) if conf is None else conf
        self.names = list(self.meta["names"])
        self.imgsz = resolve_imgsz(imgsz, self.meta, path)
        self.end2end = bool(self.meta.get("end2end"))
        self.in_graph_nms = bool(self.meta.get("nms"))

    def __call__(self, frame):
        return self.detect_batch([frame])[0]

    def detect_batch(self, frames):
        """One ``Detections`` per BGR frame (frames may differ in size)."""
        frames = [as_bgr(f) for f in frames]
        x, ratio_pads = preprocess(frames, self.imgsz)
        dets = self.postprocess(self.backend.run(x.numpy()), len(frames))
        out = []
        for det, rp, frame in zip(dets, ratio_pads, frames):
            det = scale_boxes(np.asarray(det, np.float32), rp, frame.shape[:2])
            out.append(Detections.from_array(det, self.names))
        return out

    def stream(self, source, classes=DYNAMIC_CLASSES, dilate=8, max_frames=None, reconnect=5, backoff=0.5,
               timeout=10.0):
        """A ``StreamResult`` per frame of ``source`` (anything ``--source`` takes, or a FrameReader), as
        frames come: ``for r in det.stream(0): slam.track(r.frame, r.mask)``.

        A live source that stops is reopened up to ``reconnect`` times (sources.FrameReader); one that
        never opens raises a UserError on the first ``next``. Mask classes the model lacks are ignored
        (a model with none of the default ones gives empty masks); naming only unknown ones is an error.
        """
        classes = (classes,) if isinstance(classes, (str, int)) else tuple(classes)
        known = tuple(c for c in classes if not isinstance(c, str) or c in self.names)
        if not known and classes != DYNAMIC_CLASSES:
            class_filter(Detections.from_array(np.zeros((0, 6)), self.names), classes)  # raises, naming them
        reader = source if isinstance(source, FrameReader) else FrameReader(source, reconnect, backoff, timeout)
        with reader:
            for index, name, frame, seconds in reader.frames(max_frames):
                dets = self(frame)
                yield StreamResult(index, name, frame, dets, dynamic_mask(dets, frame.shape, known, dilate), seconds)

    def postprocess(self, output, batch):
        if self.in_graph_nms:
            return [d[d[:, 4] > self.conf] for d in split_by_image(output, batch)]
        dets = postprocess(torch.from_numpy(output), conf=self.conf, iou=self.iou, max_det=self.max_det,
                           end2end=self.end2end)
        return [d.numpy() for d in dets]


def as_bgr(frame):
    frame = np.asarray(frame)
    if frame.dtype != np.uint8:
        raise UserError(f"Detector expects uint8 BGR frames, got dtype {frame.dtype}")
    if frame.ndim in (2, 3) and 0 in frame.shape[:2]:
        raise UserError(f"Detector got an empty frame (shape {frame.shape}); pass an image of at least 1x1 pixels")
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    if frame.ndim != 3 or frame.shape[2] not in (3, 4):
        raise UserError(f"Detector expects an HxWx3 BGR frame, got shape {frame.shape}")
    return frame if frame.shape[2] == 3 else cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR)


def preprocess(frames, imgsz):
    """Letterbox BGR frames into a float (B, 3, S, S) RGB tensor in [0, 1] and their ``ratio_pad`` list."""
    batch, ratio_pads = [], []
    empty = np.zeros((0, 4), np.float32)
    for frame in frames:
        img, _, r, pad = letterbox(frame, empty, int(imgsz))
        batch.append(np.ascontiguousarray(img[:, :, ::-1].transpose(2, 0, 1)))
        ratio_pads.append(((r, r), pad))
    x = torch.from_numpy(np.stack(batch)).float().div_(255.0)
    return x, ratio_pads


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
