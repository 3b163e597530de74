"""The deploy runtime a SLAM front end calls: frames in, people/cow boxes and a reject mask out.

``Detector(path)`` loads a model file once (ONNX, TensorRT engine, or a gnv2 ``.pt``) and maps each BGR
frame of any size to ``Detections`` in that frame's pixels (``preprocess``, the letterbox every runner and
parity check shares, then NMS unless the graph ends in it). ``dynamic_mask`` and ``filter_keypoints`` turn
detections into what a tracker needs, regions whose features belong to moving animals and people; both
use the same integer rectangles, so a keypoint is dropped exactly when its pixel is set in the mask.
``Detector.stream`` does both for every frame of a file, folder, camera, URL or pipeline (``sources``).
``Detector.track`` adds ids (ByteTrack, ``tracker``): the mask then comes from the tracks, so an object
whose detection drops out for a moment stays masked at its predicted box.
"""

import math
import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
import torch

from gnv2.augment.geometry import letterbox
from gnv2.runtime.backends import resolve_imgsz
from gnv2.runtime.card import check_thresholds
from gnv2.runtime.classes import DYNAMIC_CLASSES, class_ids, mask_classes
from gnv2.runtime.device import check_placement, place
from gnv2.runtime.loader import open_backend
from gnv2.runtime.nms import postprocess, split_by_image
from gnv2.runtime.sources import FrameReader
from gnv2.runtime.tracker import ByteTracker, TrackerConfig, mask_boxes
from gnv2.utils.boxes import scale_boxes
from gnv2.utils.checks import check_count
from gnv2.utils.errors import UserError

SPEED_KEYS = ("preprocess", "inference", "postprocess")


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
        return self.subset(class_filter(self, classes))

    def subset(self, keep):
        """The detections where the boolean (N,) ``keep`` is set."""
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
class Tracks:
    """One frame of ``Detector.track``: the tracker's boxes (``tracker.TrackedBox``: track_id, box, score,
    cls, predicted, age_s), the frame's detections at the deploy conf, the dynamic mask from the tracks
    (uint8 HxW, 255 = reject), its integer rectangles [x1, y1, x2, y2) and the frame's time ``t`` (s)."""

    tracked: list
    detections: Detections
    mask: np.ndarray
    rects: np.ndarray
    t: float
    names: list = field(default_factory=list)

    def __len__(self):
        return len(self.tracked)

    @property
    def ids(self):
        return [tb.track_id for tb in self.tracked]

    def to_list(self):
        """JSON-ready rows: id, box, score, class index and name, predicted (no detection this frame), age_s."""
        return [{"id": int(tb.track_id), "box": [round(float(v), 2) for v in tb.box],
                 "score": round(float(tb.score), 4), "class": int(tb.cls), "name": self.names[int(tb.cls)],
                 "predicted": bool(tb.predicted), "age_s": round(float(tb.age_s), 3)} for tb in self.tracked]


@dataclass
class StreamResult:
    """One frame of ``Detector.stream``: its index and name, the BGR frame, its detections, the dynamic
    mask (uint8 HxW, 255 = reject features there), when it was read (``time.time()``) and, with
    ``track=True``, its ``Tracks`` (the mask is then the tracks' mask)."""

    index: int
    name: str
    frame: np.ndarray
    detections: Detections
    mask: np.ndarray
    time: float
    tracks: Tracks = None


class Detector:
    """Load once, call per frame: ``det = Detector("gnv2.onnx"); dets = det(frame_bgr)``.

    NMS runs here unless the graph already ends in it (``gnv2 export --nms``); then ``conf`` can only
    raise the export's threshold and ``iou`` is the one baked into the graph. ``conf`` left out is the
    best-F1 confidence saved with the weights (a gnv2 .pt from training, or its export's metadata), else
    configs/deploy/defaults.yaml's, as are ``iou`` and ``max_det``: the file's deploy card (``self.card``).
    ``precision`` None is chosen from the CPU's flags where the runtime offers BF16 (OpenVINO); "fp32" forces.
    ``classes`` (names or indices) keeps only those detections, a class the model lacks refused in one line
    (``runtime.classes``); ``agnostic`` suppresses overlaps across classes; ``device`` and ``half`` say where a
    .pt runs (``runtime.device``). ``speed``: the last call's preprocess / inference / postprocess ms per frame.
    """

    def __init__(self, path, conf=None, iou=None, max_det=None, threads=None, providers=None, imgsz=None,
                 tracker=None, classes=None, agnostic=False, device=None, half=False, precision=None):
        given = check_thresholds(conf, iou, max_det)  # one error line before any loading
        threads = None if threads is None else check_count(threads, "threads", 1)
        providers, torch_device = check_placement(path, device, half, providers)
        backend = open_backend(path, threads=threads, providers=providers, imgsz=imgsz, precision=precision)
        self.backend = place(backend, torch_device, half)
        self.meta = self.backend.meta
        self.card, self.precision = replace(backend.card, **given), backend.precision
        self.conf, self.iou, self.max_det = self.card.conf, self.card.iou, self.card.max_det
        self.names = list(self.card.names)
        self.imgsz = resolve_imgsz(imgsz, self.meta, path)
        self.end2end = bool(self.meta.get("end2end"))
        self.in_graph_nms = bool(self.meta.get("nms"))
        self.classes = None if classes is None else class_ids(classes, self.names)
        self.agnostic = bool(agnostic)
        if self.agnostic and self.in_graph_nms:
            raise UserError(f"agnostic NMS: {path} ends in its own (class-wise) NMS; export it without --nms")
        self.speed, self.warned = {}, set()  # the last call's ms per frame; default mask classes warned about
        self.tracker = ByteTracker(TrackerConfig() if tracker is None else tracker)  # Detector.track's stream

    def __call__(self, frame):
        return self.detect_batch([frame])[0]

    def detect_batch(self, frames, conf=None):
        """One ``Detections`` per BGR frame (frames may differ in size), scores above ``conf`` (None: self.conf)."""
        stamps = [time.perf_counter()]
        frames = [as_bgr(f) for f in frames]
        x, ratio_pads = preprocess(frames, self.imgsz)
        stamps.append(time.perf_counter())
        raw = self.backend.run(x.numpy())
        stamps.append(time.perf_counter())
        dets = self.postprocess(raw, len(frames), conf)
        out = []
        for det, rp, frame in zip(dets, ratio_pads, frames):
            det = scale_boxes(np.asarray(det, np.float32), rp, frame.shape[:2])
            out.append(Detections.from_array(det, self.names))
        stamps.append(time.perf_counter())
        self.speed = {k: (b - a) * 1e3 / len(frames) for k, a, b in zip(SPEED_KEYS, stamps, stamps[1:])}
        return out

    def track(self, frame, t=None, classes=DYNAMIC_CLASSES, dilate=8):
        """``Tracks`` of one frame of this Detector's stream: ``tr = det.track(frame, t)``; ``tr.mask``.

        ``t`` is the frame's time in seconds (a video's index / fps, a live frame's ``time.monotonic()``
        at capture; None: the monotonic clock now). ByteTrack's second stage needs the weak candidates,
        so the model runs at min(conf, tracker low); ``tr.detections`` keeps the deploy conf.
        ``reset_tracks()`` before another stream.
        """
        return self.track_with(self.tracker, frame, time.monotonic() if t is None else t,
                               mask_classes(classes, self.names, self.warned), dilate)

    def reset_tracks(self):
        self.tracker.reset()

    def track_with(self, tracker, frame, t, classes, dilate):
        if isinstance(t, bool) or not isinstance(t, (int, float, np.number)) or not math.isfinite(t):
            raise UserError(f"Detector.track: t={t!r} must be the frame's time in seconds (a finite number)")
        candidates = self.detect_batch([frame], conf=min(self.conf, tracker.config.low))[0]
        tracked = tracker.update(candidates.boxes, candidates.scores, candidates.classes, float(t))
        dets = candidates.subset(candidates.scores > self.conf)
        # the mask: the reported tracks and this frame's detections, so it never holds less than dynamic_mask's
        # (a new object before min_hits confirms it, a detection too weak to start a track)
        rects = unique_rows(reject_rects(tracked_detections(tracked, self.names, dets), classes, dilate))
        return Tracks(tracked, dets, rects_mask(rects, np.shape(frame)), rects, float(t), self.names)

    def stream(self, source, classes=DYNAMIC_CLASSES, dilate=8, max_frames=None, reconnect=5, backoff=0.5,
               timeout=10.0, track=False, credentials=None, log=None, vid_stride=1):
        """A ``StreamResult`` per frame of ``source`` (anything ``--source`` takes, or a FrameReader), as
        frames come: ``for r in det.stream(0): slam.track(r.frame, r.mask)``.

        A live source that stops is reopened up to ``reconnect`` times (sources.FrameReader); one that
        never opens raises a UserError on the first ``next``. Mask classes the model lacks are ignored
        with a warning (a model with none of the default ones gives empty masks); naming one is an error.
        ``track=True`` tracks the frames with a tracker of this stream's own (``frame_time`` clocks them)
        and gives each result its ``Tracks`` and their mask. ``credentials`` (``"user:password"`` or a pair,
        e.g. from ``os.environ``) join a stream URL only when it opens; ``log``: a file for OpenCV's lines;
        ``vid_stride`` keeps every N-th frame (or image of a folder); the index stays the source's.
        """
        known = mask_classes(classes, self.names, self.warned)
        reader = source if isinstance(source, FrameReader) else FrameReader(source, reconnect, backoff, timeout,
                                                                            credentials=credentials, log=log,
                                                                            vid_stride=vid_stride)
        tracker = ByteTracker(self.tracker.config) if track else None
        with reader:
            for index, name, frame, seconds in reader.frames(max_frames):
                if tracker is None:
                    dets = self(frame)
                    mask = dynamic_mask(dets, frame.shape, known, dilate)
                    yield StreamResult(index, name, frame, dets, mask, seconds)
                    continue
                tracks = self.track_with(tracker, frame, frame_time(reader, index), known, dilate)
                yield StreamResult(index, name, frame, tracks.detections, tracks.mask, seconds, tracks)

    def postprocess(self, output, batch, conf=None):
        """Per-image (N, 6) detections above ``conf`` (the deploy confidence when None)."""
        conf = self.conf if conf is None else conf
        if self.in_graph_nms:
            keep = (lambda d: d[:, 4] > conf) if self.classes is None else (
                lambda d: (d[:, 4] > conf) & np.isin(d[:, 5].astype(np.int64), self.classes))
            return [d[keep(d)] for d in split_by_image(output, batch)]
        dets = postprocess(torch.from_numpy(output), conf=conf, iou=self.iou, max_det=self.max_det,
                           end2end=self.end2end, classes=self.classes, agnostic=self.agnostic)
        return [d.numpy() for d in dets]


def frame_time(reader, index):
    """A frame's time for the tracker (s): a file's or folder's index / fps, so a slow model changes nothing;
    a live frame's monotonic clock as it comes (the reader yields right after the read; wall time can jump)."""
    return time.monotonic() if reader.source.live else index / reader.fps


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

    A class the model lacks is a UserError naming it; of the default ``DYNAMIC_CLASSES`` those the model
    lacks are left out (``runtime.classes``), so the default works for any model.
    """
    if classes is None:
        return np.ones(len(detections), bool)
    return np.isin(detections.classes, class_ids(classes, detections.names))


def tracked_detections(tracked, names, detections=None):
    """The reported tracks (``tracker.TrackedBox``), then ``detections`` if given, as one ``Detections``
    (float64 boxes, as the tracker computes them) for the mask rules: what the mask holds while tracking."""
    boxes, classes = mask_boxes(tracked)
    scores = np.array([tb.score for tb in tracked], np.float64)
    if detections is not None:
        boxes = np.concatenate([boxes, np.asarray(detections.boxes, np.float64).reshape(-1, 4)])
        classes = np.concatenate([classes, np.asarray(detections.classes, np.int64)])
        scores = np.concatenate([scores, np.asarray(detections.scores, np.float64)])
    return Detections(boxes, scores, classes, list(names))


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
    return rects_mask(reject_rects(detections, classes, dilate), frame_shape)


def rects_mask(rects, frame_shape):
    """uint8 (H, W) mask, 255 inside the (K, 4) half-open pixel rectangles (clipped to the frame)."""
    h, w = frame_shape[:2]
    mask = np.zeros((h, w), np.uint8)
    for x1, y1, x2, y2 in rects:
        mask[max(y1, 0):max(min(y2, h), 0), max(x1, 0):max(min(x2, w), 0)] = 255
    return mask


def unique_rows(rects):
    """``rects`` without repeated rows, first occurrences in order (a matched track's box is its detection's)."""
    _, first = np.unique(rects, axis=0, return_index=True)
    return rects[np.sort(first)]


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
