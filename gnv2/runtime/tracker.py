"""ByteTrack for the robot: track ids, and a dynamic mask that does not blink when a detection drops out.

Written here from the ByteTrack paper (Zhang et al., 2022), not taken from any package: the reference's
trackers and BoxMOT are AGPL-3.0, supervision no longer ships one, and ``trackers`` pulls in the GUI
``opencv-python``. One Kalman filter per track on (cx, cy, aspect, h) with constant velocity (state of 8,
float64, noise scaled by h with std weights 1/20 for position and 1/160 for velocity, as the paper's
DeepSORT filter), and two association stages per class (cost 1 - IoU, ``scipy.optimize.linear_sum_assignment``):

1. detections with score >= ``high`` against every tracked and lost track's prediction (IoU >= ``match_iou``);
2. detections with ``low`` <= score < ``high`` against the tracked (not lost) tracks left (IoU >= ``low_match_iou``):
   a cow half behind a gate scores low, and this stage keeps its id instead of dropping it;
3. unconfirmed tracks against the high detections left; unmatched unconfirmed tracks are dropped;
4. a new track from each high detection left with score >= ``new_track``.

Time: the motion model steps once per ``update`` call (dt = 1 frame), because the paper's noise weights are
per frame and a camera's frames come at a steady rate, while the buffer and the hold are seconds, because
what is irregular is the gap a reconnecting stream leaves: a track is forgotten ``buffer_s`` after its last
detection (tested before matching, so a reconnect longer than that starts every id afresh, and the next
frame counts as a stream's first) and a lost track's predicted box is reported, and masked, for ``hold_s``.
A track matched in a frame reports the detection's own box, so where every object is detected the mask is
exactly ``dynamic_mask``'s. A new track is reported from its ``min_hits``-th detection (at once on the
first frame of a stream). Same inputs, same ids: nothing here is random, ids count up from 1.
"""

from dataclasses import dataclass

import numpy as np

from gnv2.utils.errors import UserError

STD_POSITION = 1.0 / 20  # the paper's noise weights, times the box height
STD_VELOCITY = 1.0 / 160
GATED = 1e3  # cost of a pair below the IoU gate: more than any sum of real costs, so matches are maximised first


@dataclass(frozen=True)
class TrackerConfig:
    high: float = 0.5  # first-stage detections (score >= high)
    low: float = 0.1  # second stage takes low <= score < high; the detector must run at conf <= low
    new_track: float = 0.6  # a new track starts only from an unmatched detection this confident
    match_iou: float = 0.2  # min IoU to match in stage 1 (cost 1 - IoU <= 0.8), and unconfirmed tracks
    low_match_iou: float = 0.5
    buffer_s: float = 1.0  # a lost track is forgotten after this long without a detection (seconds)
    hold_s: float = 0.5  # a lost track's predicted box stays in the dynamic mask this long (<= buffer_s)
    min_hits: int = 2  # detections before a new track is confirmed (first frame of a stream: at once)

    def __post_init__(self):
        for name in ("high", "low", "new_track", "match_iou", "low_match_iou"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise UserError(f"TrackerConfig.{name}={getattr(self, name)}: expected a value in [0, 1]")
        if self.low > self.high:
            raise UserError(f"TrackerConfig: low={self.low} is above high={self.high}; expected low <= high")
        if not 0.0 <= self.hold_s <= self.buffer_s:
            raise UserError(f"TrackerConfig: hold_s={self.hold_s}, buffer_s={self.buffer_s}; "
                            f"expected 0 <= hold_s <= buffer_s (a forgotten track cannot be held)")
        if int(self.min_hits) != self.min_hits or self.min_hits < 1:
            raise UserError(f"TrackerConfig.min_hits={self.min_hits}: expected an integer >= 1")


@dataclass(frozen=True)
class TrackedBox:
    track_id: int
    box: np.ndarray  # (4,) xyxy float64, frame pixels
    score: float
    cls: int
    predicted: bool  # True: no detection this frame, box is the motion model's prediction
    age_s: float  # seconds since the track's last detection (0.0 when matched this frame)


def box_iou(a, b):
    """(N, M) IoU of xyxy boxes, float64; 0 where the union is empty."""
    a, b = a[:, None], b[None]
    w = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0.0, None)
    h = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0.0, None)
    inter = w * h
    union = (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1]) + (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1]) - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def match(iou, same_class, min_iou):
    """(rows, cols) of the min-cost assignment on 1 - IoU, keeping pairs of one class with IoU >= min_iou.

    Rows and columns without any allowed pair are left out before solving: they can only take gated cells;
    where the allowed pairs are already disjoint (objects apart, the usual case) they are the optimum.
    """
    allowed = same_class & (iou >= min_iou)
    rows, cols = np.flatnonzero(allowed.any(1)), np.flatnonzero(allowed.any(0))
    if len(rows) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    sub = allowed[rows][:, cols]
    if len(rows) == len(cols) and (sub.sum(1) == 1).all() and (sub.sum(0) == 1).all():
        r, c = np.nonzero(sub)
        return rows[r], cols[c]
    # imported here, not with the module: scipy.optimize took 0.7 s of every predict start-up
    from scipy.optimize import linear_sum_assignment

    cost = np.where(sub, 1.0 - iou[rows][:, cols], GATED)
    r, c = linear_sum_assignment(cost)
    keep = sub[r, c]
    return rows[r[keep]], cols[c[keep]]


def xyah(boxes):
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    return np.stack([boxes[:, 0] + w / 2, boxes[:, 1] + h / 2, w / h, h], 1)


def xyxy(mean):
    w, h = mean[:, 2] * mean[:, 3], mean[:, 3]
    return np.stack([mean[:, 0] - w / 2, mean[:, 1] - h / 2, mean[:, 0] + w / 2, mean[:, 1] + h / 2], 1)


def noise_std(h, weights):
    """(N, 4) std devs [w h, w h, aspect std, w h] for heights h."""
    hp = weights[0] * h
    return np.stack([hp, hp, np.full_like(h, weights[1]), hp], 1)


def kalman_init(z):
    """Mean (N, 8) and covariance (N, 8, 8) of new tracks at measurements z (N, 4) xyah, velocity 0."""
    mean = np.concatenate([z, np.zeros_like(z)], 1)
    std = np.concatenate([noise_std(z[:, 3], (2 * STD_POSITION, 1e-2)), noise_std(z[:, 3], (10 * STD_VELOCITY, 1e-5))], 1)
    return mean, std[:, :, None] ** 2 * np.eye(8)


def kalman_predict(mean, cov):
    """One constant-velocity step (dt = 1 frame): F P F^T written out in blocks, plus the h-scaled Q."""
    h = mean[:, 3]
    q = np.concatenate([noise_std(h, (STD_POSITION, 1e-2)), noise_std(h, (STD_VELOCITY, 1e-5))], 1) ** 2
    mean = np.concatenate([mean[:, :4] + mean[:, 4:], mean[:, 4:]], 1)
    a, b, c = cov[:, :4, :4], cov[:, :4, 4:], cov[:, 4:, 4:]
    bt = cov[:, 4:, :4]
    top = np.concatenate([a + b + bt + c, b + c], 2)
    bottom = np.concatenate([bt + c, c], 2)
    cov = np.concatenate([top, bottom], 1) + q[:, :, None] * np.eye(8)
    return mean, cov


def kalman_update(mean, cov, z):
    """Correct (N, 8) / (N, 8, 8) states with measurements z (N, 4) xyah."""
    r = noise_std(mean[:, 3], (STD_POSITION, 1e-1)) ** 2
    s = cov[:, :4, :4] + r[:, :, None] * np.eye(4)
    gain = np.linalg.solve(s, cov[:, :4, :]).transpose(0, 2, 1)  # P H^T S^-1, S and P symmetric
    mean = mean + np.einsum("nij,nj->ni", gain, z - mean[:, :4])
    cov = cov - gain @ s @ gain.transpose(0, 2, 1)
    return mean, cov


TRACKED, LOST = 0, 1


class ByteTracker:
    """``tracker.update(boxes, scores, classes, t)`` per frame; all track state lives in arrays, one row a track."""

    def __init__(self, config: TrackerConfig = TrackerConfig()):
        self.config = config
        self.reset()

    def reset(self):
        self.next_id = 1
        self.last_t = None
        self.ids = np.zeros(0, np.int64)
        self.cls = np.zeros(0, np.int64)
        self.state = np.zeros(0, np.int64)  # TRACKED or LOST
        self.hits = np.zeros(0, np.int64)  # detections so far; confirmed at min_hits (or at birth on a first frame)
        self.confirmed = np.zeros(0, bool)
        self.t_last = np.zeros(0, np.float64)  # time of the last detection
        self.score = np.zeros(0, np.float64)
        self.box = np.zeros((0, 4), np.float64)  # last detection's box, or the prediction while lost
        self.mean = np.zeros((0, 8), np.float64)
        self.cov = np.zeros((0, 8, 8), np.float64)

    def _keep(self, keep):
        for name in ("ids", "cls", "state", "hits", "confirmed", "t_last", "score", "box", "mean", "cov"):
            setattr(self, name, getattr(self, name)[keep])

    def update(self, boxes, scores, classes, t: float) -> list:
        """One frame at time t (seconds, monotonically non-decreasing): arrays (N,4) xyxy, (N,), (N,) int.
        Returns the confirmed tracks matched this frame (predicted=False) and the lost tracks still within
        hold_s (predicted=True), sorted by track_id."""
        cfg = self.config
        boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
        scores = np.asarray(scores, np.float64).reshape(-1)
        classes = np.asarray(classes).reshape(-1).astype(np.int64)
        if not len(boxes) == len(scores) == len(classes):
            raise UserError(f"ByteTracker.update: {len(boxes)} boxes, {len(scores)} scores, {len(classes)} classes; "
                            f"expected one score and one class per box")
        t = float(t)
        if not np.isfinite(t):
            raise UserError(f"ByteTracker.update: time {t}: expected the frame's time in seconds, a finite number")
        if self.last_t is not None and t < self.last_t:
            raise UserError(f"ByteTracker.update: time {t} s is before the previous frame's {self.last_t} s; "
                            f"timestamps must not decrease (call reset() for a new stream)")
        first_frame = self.last_t is None or t - self.last_t > cfg.buffer_s  # a stream's first, or after a reconnect
        self.last_t = t
        self._keep(t - self.t_last <= cfg.buffer_s)  # forgotten before matching: a long reconnect gap ends ids
        sized = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])  # a zero-area box has no aspect to track
        boxes, scores, classes = boxes[sized], scores[sized], classes[sized]

        if len(self.ids):
            self.mean[self.state == LOST, 7] = 0.0  # a lost box keeps its size
            self.mean, self.cov = kalman_predict(self.mean, self.cov)
        pred = xyxy(self.mean)
        matched_track = np.zeros(len(self.ids), bool)
        det_used = np.zeros(len(boxes), bool)
        high = np.flatnonzero(scores >= cfg.high)
        low = np.flatnonzero((scores >= cfg.low) & (scores < cfg.high))
        pairs = []

        def stage(tracks, dets, min_iou):
            if len(tracks) == 0 or len(dets) == 0:
                return
            r, c = match(box_iou(pred[tracks], boxes[dets]), self.cls[tracks][:, None] == classes[dets][None], min_iou)
            pairs.append((tracks[r], dets[c]))
            matched_track[tracks[r]] = True
            det_used[dets[c]] = True

        stage(np.flatnonzero(self.confirmed), high, cfg.match_iou)
        stage(np.flatnonzero(self.confirmed & ~matched_track & (self.state == TRACKED)), low[~det_used[low]],
              cfg.low_match_iou)
        stage(np.flatnonzero(~self.confirmed), high[~det_used[high]], cfg.match_iou)

        tr = np.concatenate([p[0] for p in pairs]) if pairs else np.zeros(0, np.int64)
        de = np.concatenate([p[1] for p in pairs]) if pairs else np.zeros(0, np.int64)
        if len(tr):
            self.mean[tr], self.cov[tr] = kalman_update(self.mean[tr], self.cov[tr], xyah(boxes[de]))
            self.box[tr], self.score[tr], self.t_last[tr] = boxes[de], scores[de], t
            self.state[tr] = TRACKED
            self.hits[tr] += 1
            self.confirmed[tr] |= self.hits[tr] >= cfg.min_hits
        lost = ~matched_track
        self.state[lost] = LOST
        self.box[lost] = pred[lost]
        self._keep(self.confirmed | matched_track)  # an unconfirmed track that misses a frame is dropped

        born = high[~det_used[high] & (scores[high] >= cfg.new_track)]
        self._add(boxes[born], scores[born], classes[born], t, first_frame or cfg.min_hits <= 1)
        return self._report(t)

    def _add(self, boxes, scores, classes, t, confirmed):
        n = len(boxes)
        if n == 0:
            return
        mean, cov = kalman_init(xyah(boxes))
        self.ids = np.concatenate([self.ids, self.next_id + np.arange(n)])
        self.next_id += n
        self.cls = np.concatenate([self.cls, classes])
        self.state = np.concatenate([self.state, np.full(n, TRACKED)])
        self.hits = np.concatenate([self.hits, np.ones(n, np.int64)])
        self.confirmed = np.concatenate([self.confirmed, np.full(n, confirmed)])
        self.t_last = np.concatenate([self.t_last, np.full(n, t)])
        self.score = np.concatenate([self.score, scores])
        self.box = np.concatenate([self.box, boxes])
        self.mean = np.concatenate([self.mean, mean])
        self.cov = np.concatenate([self.cov, cov])

    def _report(self, t):
        age = t - self.t_last
        show = self.confirmed & ((self.state == TRACKED) | (age <= self.config.hold_s))
        order = np.flatnonzero(show)[np.argsort(self.ids[show], kind="stable")]
        return [TrackedBox(int(self.ids[i]), self.box[i].copy(), float(self.score[i]), int(self.cls[i]),
                           bool(self.state[i] == LOST), float(age[i]) if self.state[i] == LOST else 0.0)
                for i in order]


def mask_boxes(tracked):
    """Boxes (M, 4) float64 and classes (M,) int64 of what the dynamic mask holds: every reported track,
    matched or predicted (``update`` already left out lost tracks past ``hold_s``)."""
    boxes = np.array([tb.box for tb in tracked], np.float64).reshape(-1, 4)
    return boxes, np.array([tb.cls for tb in tracked], np.int64)

