"""Synthetic detection streams with ground truth, and the figures a tracker is judged by (no detector needed).

``moving_objects`` makes objects that move on straight or curved paths, with box noise, scores that dip into
ByteTrack's low band, random misses and occlusions (frame ranges without a detection), at any timestamps;
``id_stats`` says how well each object kept one id, ``mask_coverage`` how much of each object the mask hides.
The tracker tests (Python and C++) and ``benchmarks/track.py`` share them, so their figures mean the same.
"""

from dataclasses import dataclass, field

import numpy as np

from gnv2.runtime.tracker import ByteTracker, TrackerConfig, box_iou

NAMES = ["person", "cow", "dog"]


@dataclass
class Stream:
    """Per frame t: ``dets[t]`` = (boxes (N, 4) float64, scores (N,), classes (N,), object index (N,)); the true
    boxes ``truth`` (T, K, 4) of the K objects, ``times`` (T,) seconds, frame ``shape`` (h, w)."""

    times: np.ndarray
    truth: np.ndarray
    classes: np.ndarray
    dets: list
    shape: tuple = (720, 1280)
    names: list = field(default_factory=lambda: list(NAMES))


def paths(rng, n, frames, shape, curved):
    """(frames, n, 2) centres: straight lines at 1-4 px/frame, or circles' arcs of radius 60-200 px."""
    h, w = shape
    k = np.arange(frames)[:, None]
    start = rng.uniform([0.2 * w, 0.2 * h], [0.8 * w, 0.8 * h], (n, 2))
    speed, heading = rng.uniform(1, 4, n), rng.uniform(0, 2 * np.pi, n)
    line = start + k[..., None] * (speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], 1))
    radius, turn = rng.uniform(60, 200, n), rng.choice([-1, 1], n) * speed / rng.uniform(60, 200, n)
    angle = heading + turn * k
    arc = start + radius[:, None] * np.stack([np.cos(angle) - np.cos(heading), np.sin(angle) - np.sin(heading)], -1)
    return np.where(np.asarray(curved)[:, None], arc, line)


def boxes_at(centres, sizes):
    half = sizes / 2
    return np.concatenate([centres - half, centres + half], -1)


def detect(rng, truth, classes, noise_px=1.5, miss_rate=0.05, low_rate=0.1, hidden=None):
    """Per frame (boxes, scores, classes, objects) from true boxes (T, K, 4): gaussian corner noise, a score of
    0.6-0.95 or, at ``low_rate``, of 0.15-0.45 (the second stage's band), a miss at ``miss_rate``, and none
    where ``hidden`` (T, K) is set or the object is out of the frame (all nan)."""
    frames, k = truth.shape[:2]
    hidden = np.zeros((frames, k), bool) if hidden is None else hidden
    out = []
    for t in range(frames):
        seen = ~hidden[t] & (rng.random(k) >= miss_rate) & ~np.isnan(truth[t, :, 0])
        idx = np.flatnonzero(seen)
        boxes = truth[t, idx] + rng.normal(0, noise_px, (len(idx), 4))
        low = rng.random(len(idx)) < low_rate
        scores = np.where(low, rng.uniform(0.15, 0.45, len(idx)), rng.uniform(0.6, 0.95, len(idx)))
        order = rng.permutation(len(idx))  # detectors list boxes by score, not by object
        out.append((boxes[order], scores[order], classes[idx][order], idx[order]))
    return out


def moving_objects(seed=0, n=6, frames=150, fps=30.0, curved=0.5, noise_px=1.5, miss_rate=0.05, low_rate=0.1,
                   occlusions=(), times=None, shape=(720, 1280), n_classes=2):
    """``n`` objects of random size (40-120 px) and class, a ``curved`` share of them on arcs; ``occlusions`` are
    (object, first frame, frames) without a detection; ``times`` (T,) replaces the steady ``fps`` clock."""
    rng = np.random.default_rng(seed)
    bent = rng.random(n) < curved
    sizes = rng.uniform(40, 120, (n, 2))
    truth = boxes_at(paths(rng, n, frames, shape, bent), sizes)
    classes = rng.integers(0, n_classes, n)
    hidden = np.zeros((frames, n), bool)
    for obj, first, length in occlusions:
        hidden[first:first + length, obj] = True
    times = np.arange(frames) / fps if times is None else np.asarray(times, np.float64)
    return Stream(times, truth, classes, detect(rng, truth, classes, noise_px, miss_rate, low_rate, hidden), shape)


def crossing(seed=0, same_class=True, frames=90, fps=30.0, speed=4.0, offset=10.0, hide_rear=True, **detect_args):
    """Two objects (80 x 160 px) walking towards each other on one row (``offset`` px apart vertically): they
    overlap for about 20 frames, and with ``hide_rear`` the second is not detected while its IoU with the
    first is above 0.3 (it walks behind); ``same_class`` False makes them a person and a cow."""
    rng = np.random.default_rng(seed)
    k = np.arange(frames)[:, None]
    mid = speed * frames / 2
    x = np.concatenate([300 + k * speed, 300 + 2 * mid - k * speed], 1)
    centres = np.stack([x, np.broadcast_to(np.array([360.0, 360.0 + offset]), x.shape)], -1)
    truth = boxes_at(centres, np.array([[80.0, 160.0], [84.0, 164.0]]))
    classes = np.array([0, 0 if same_class else 1])
    hidden = np.zeros((frames, 2), bool)
    if hide_rear:
        hidden[:, 1] = [box_iou(a[None], b[None])[0, 0] > 0.3 for a, b in truth]
    return Stream(np.arange(frames) / fps, truth, classes, detect(rng, truth, classes, hidden=hidden, **detect_args),
                  (720, 1280))


def run(stream, config=TrackerConfig()):
    """The tracker's report for every frame of ``stream``."""
    tracker = ByteTracker(config)
    return [tracker.update(b, s, c, t) for (b, s, c, _), t in zip(stream.dets, stream.times)]


def reported_ids(stream, reports):
    """(T, K) id each object's detection was reported under (0: not reported, or no detection that frame).

    A matched track reports its detection's own box, so the detection (and its object) is found exactly.
    """
    ids = np.zeros(stream.truth.shape[:2], np.int64)
    for t, ((boxes, _, _, objects), report) in enumerate(zip(stream.dets, reports)):
        for tb in report:
            if not tb.predicted:
                hit = np.flatnonzero((boxes == tb.box).all(1))
                ids[t, objects[hit]] = tb.track_id
    return ids


def id_stats(stream, reports):
    """Per object: ``kept`` = share of its detected frames reported under its most frequent id, ``switches`` =
    how often the reported id changes between consecutive reported frames; and their totals."""
    ids = reported_ids(stream, reports)
    detected = np.zeros_like(ids, dtype=bool)
    for t, (_, _, _, objects) in enumerate(stream.dets):
        detected[t, objects] = True
    kept, switches = [], []
    for k in range(ids.shape[1]):
        seq = ids[detected[:, k], k]
        named = seq[seq > 0]
        main = np.bincount(named).argmax() if len(named) else 0
        kept.append(float((seq == main).mean()) if len(seq) and main else 0.0)
        switches.append(int((np.diff(named) != 0).sum()))
    return {"kept": kept, "switches": switches, "min_kept": min(kept), "total_switches": sum(switches)}


def box_coverage(mask, box):
    """Share of the pixels of true box ``box`` (the part inside the frame) that are set in ``mask``."""
    h, w = mask.shape
    x1, y1 = int(max(np.floor(box[0]), 0)), int(max(np.floor(box[1]), 0))
    x2, y2 = int(min(np.ceil(box[2]), w)), int(min(np.ceil(box[3]), h))
    if x2 <= x1 or y2 <= y1:
        return 1.0
    return float((mask[y1:y2, x1:x2] > 0).mean())


def mask_coverage(stream, masks):
    """(T, K) share of each object's true box that the frame's mask covers (nan where the object is absent)."""
    cover = np.full(stream.truth.shape[:2], np.nan)
    for t, mask in enumerate(masks):
        for k, box in enumerate(stream.truth[t]):
            if not np.isnan(box[0]):
                cover[t, k] = box_coverage(mask, box)
    return cover
