"""ByteTracker (gnv2/runtime/tracker.py) and the mask from tracks (track_mask.py) on synthetic detection
streams made here (gnv2.runtime.track_synth: true paths, noisy boxes, low-band scores, misses, occlusions):
ids kept, id switches counted, the hold rule of the mask in seconds, and uneven timestamps."""

import numpy as np
import pytest

from gnv2.runtime.detector import Detections, dynamic_mask
from gnv2.runtime.track_mask import tracked_mask, tracked_rects
from gnv2.runtime.track_synth import (Stream, box_coverage, crossing, id_stats, mask_coverage, moving_objects,
                                      reported_ids, run)
from gnv2.runtime.tracker import ByteTracker, TrackerConfig, box_iou, mask_boxes
from gnv2.utils.errors import UserError

OCCLUSIONS = [(0, 40, 4), (1, 80, 6), (2, 100, 8)]  # (object, first frame, frames): 0.13-0.27 s at 30 fps


def detections_of(stream, t):
    boxes, scores, classes, _ = stream.dets[t]
    return Detections(boxes, scores, classes, stream.names)


@pytest.mark.parametrize("seed", range(4))
def test_objects_keep_one_id_through_noise_misses_and_occlusions(seed):
    stream = moving_objects(seed, n=8, frames=150, curved=0.5, noise_px=1.5, miss_rate=0.05, low_rate=0.1,
                            occlusions=OCCLUSIONS)
    stats = id_stats(stream, run(stream))
    assert stats["min_kept"] >= 0.95, stats["kept"]
    assert stats["total_switches"] == 0, stats["switches"]


@pytest.mark.parametrize("same_class", [True, False])
@pytest.mark.parametrize("seed", range(3))
def test_crossing_objects_keep_their_ids(seed, same_class):
    stream = crossing(seed, same_class=same_class, hide_rear=True)
    hidden = sum(1 not in objects for _, _, _, objects in stream.dets)
    assert hidden >= 12  # the rear one is out of sight for 0.4 s or more, through the overlap
    reports = run(stream)
    stats = id_stats(stream, reports)
    assert stats["min_kept"] >= 0.95 and stats["switches"] == [0, 0], stats
    ids = reported_ids(stream, reports)
    first, second = (set(ids[:, k][ids[:, k] > 0]) for k in range(2))
    assert len(first) == len(second) == 1 and first != second
    classes = {tb.track_id: set() for r in reports for tb in r}
    for tb in (tb for r in reports for tb in r):
        classes[tb.track_id].add(tb.cls)
    assert all(len(c) == 1 for c in classes.values())  # matching stays within a class


def test_id_switches_are_counted_when_ids_do_swap():
    """The counter itself: two same-class objects that swap places between two frames swap ids."""
    a, b = np.array([[100.0, 100, 180, 260]]), np.array([[150.0, 100, 230, 260]])
    truth = np.stack([np.concatenate([a, b])] * 6)
    truth[3:] = truth[3:, ::-1]
    dets = [(truth[t], np.full(2, 0.9), np.zeros(2, np.int64), np.arange(2)) for t in range(6)]
    stream = Stream(np.arange(6) / 30, truth, np.zeros(2, np.int64), dets)
    stats = id_stats(stream, run(stream))
    assert stats["switches"] == [1, 1] and stats["total_switches"] == 2


def one_object(frames, gap, fps=30.0, speed=3.0):
    """One person moving right at ``speed`` px/frame, detected at 0.9 except in frames ``gap`` (a range)."""
    k = np.arange(frames, dtype=np.float64)
    truth = np.stack([100 + speed * k, 200 + 0 * k, 180 + speed * k, 360 + 0 * k], 1)[:, None]
    dets = [(np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64)) if t in gap else
            (truth[t], np.array([0.9]), np.array([0]), np.array([0])) for t in range(frames)]
    return Stream(k / fps, truth, np.array([0]), dets, (480, 960))


@pytest.mark.parametrize("hold_s", [0.45, 0.21])  # between frames: no boundary left to rounding
def test_mask_covers_a_dropped_object_for_hold_s_and_no_longer(hold_s):
    stream = one_object(60, range(20, 45))  # last detection at frame 19, 25 frames (0.83 s < buffer_s) without
    reports = run(stream, TrackerConfig(hold_s=hold_s))
    held = 0
    for t in range(20, 45):
        age = stream.times[t] - stream.times[19]
        mask = tracked_mask(reports[t], stream.shape, stream.names)
        if age <= hold_s:
            (tb,) = reports[t]
            assert tb.predicted and tb.age_s == pytest.approx(age) and tb.track_id == 1
            assert box_coverage(mask, stream.truth[t, 0]) == 1.0  # the prediction follows the motion
            held += 1
        else:
            assert reports[t] == [] and not mask.any()
    assert held == int(hold_s * 30 + 1e-9)
    assert [tb.track_id for tb in reports[45]] == [1] and not reports[45][0].predicted  # back, same id
    without = [dynamic_mask(detections_of(stream, t), stream.shape) for t in range(20, 45)]
    assert not any(m.any() for m in without)  # the detector alone leaves the hole


def test_curved_motion_is_covered_through_a_short_gap():
    stream = moving_objects(3, n=6, frames=90, curved=1.0, noise_px=1.0, miss_rate=0.0, low_rate=0.0,
                            occlusions=[(k, 40, 6) for k in range(6)])
    reports = run(stream)
    cover = mask_coverage(stream, [tracked_mask(r, stream.shape, stream.names, classes=stream.names)
                                   for r in reports])
    assert all(tb.predicted for tb in reports[45]) and len(reports[45]) == 6
    assert np.nanmin(cover[40:46]) >= 0.9, cover[40:46].round(3)
    assert np.nanmin(cover) >= 0.9


def test_mask_from_tracks_covers_more_frames_than_detections_alone():
    stream = moving_objects(1, n=8, frames=150, miss_rate=0.1, low_rate=0.1, occlusions=OCCLUSIONS)
    reports = run(stream)
    plain, tracks, both = [], [], []
    for t, report in enumerate(reports):
        dets = detections_of(stream, t)
        deploy = dets.subset(dets.scores > 0.25)
        plain.append(dynamic_mask(deploy, stream.shape, stream.names))
        tracks.append(tracked_mask(report, stream.shape, stream.names, classes=stream.names))
        both.append(tracked_mask(report, stream.shape, stream.names, classes=stream.names, detections=deploy))
        assert not (plain[-1] & ~both[-1]).any()  # with the detections, tracking only adds to the mask
    share = {name: float((np.nanmin(mask_coverage(stream, masks), 1) >= 0.99).mean())
             for name, masks in (("plain", plain), ("tracks", tracks), ("both", both))}
    assert share["plain"] < 0.6 and share["tracks"] >= 0.95 and share["both"] >= share["tracks"], share


def test_mask_is_dynamic_mask_when_every_object_is_detected():
    stream = moving_objects(2, n=5, frames=30, miss_rate=0.0, low_rate=0.0)
    for t, report in enumerate(run(stream)):
        dets = detections_of(stream, t)
        assert len(report) == 5 and not any(tb.predicted for tb in report)
        assert np.array_equal(tracked_mask(report, stream.shape, stream.names), dynamic_mask(dets, stream.shape))
        assert np.array_equal(np.sort(tracked_rects(report, stream.names), 0),
                              np.sort(tracked_rects([], stream.names, detections=dets), 0))
        boxes, classes = mask_boxes(report)
        assert boxes.shape == (5, 4) and classes.dtype == np.int64


def jittered_times(rng, frames, gap_at=None, gap_s=0.0):
    """Frame times 25-45 ms apart, with one gap of ``gap_s`` before frame ``gap_at``."""
    dt = rng.uniform(0.025, 0.045, frames)
    dt[0] = 0.0
    if gap_at is not None:
        dt[gap_at] = gap_s
    return np.cumsum(dt)


@pytest.mark.parametrize("gap_s, same_ids", [(2.0, False), (1.2, False), (0.4, True), (0.9, True)])
def test_reconnect_gap_longer_than_buffer_ends_tracks(gap_s, same_ids):
    times = jittered_times(np.random.default_rng(0), 120, gap_at=60, gap_s=gap_s)
    stream = moving_objects(4, n=6, frames=120, miss_rate=0.0, low_rate=0.0, times=times)
    reports = run(stream)
    before, after = {tb.track_id for tb in reports[59]}, {tb.track_id for tb in reports[60]}
    assert len(before) == 6 and not any(tb.predicted for tb in reports[60])
    if same_ids:
        assert after == before
    else:  # all forgotten, and the frame after the gap counts as a stream's first: reported at once, new ids
        assert len(after) == 6 and not after & before and min(after) == 7
    stats = id_stats(stream, reports)
    assert stats["total_switches"] == (0 if same_ids else 6)


def test_uneven_spacing_keeps_ids():
    times = jittered_times(np.random.default_rng(1), 150)
    stream = moving_objects(5, n=8, frames=150, times=times, occlusions=OCCLUSIONS)
    stats = id_stats(stream, run(stream))
    assert stats["min_kept"] >= 0.95 and stats["total_switches"] == 0, stats


def test_new_tracks_need_confident_detections_and_min_hits():
    tracker = ByteTracker()
    box = np.array([[100.0, 100, 150, 200]])
    assert [tb.track_id for tb in tracker.update(box, [0.9], [0], 0.0)] == [1]  # first frame: at once
    tracker.reset()
    assert tracker.update(np.zeros((0, 4)), [], [], 0.0) == []
    assert tracker.update(box, [0.55], [0], 0.033) == []  # >= high but < new_track: no track starts
    assert tracker.update(box, [0.3], [0], 0.066) == []  # low band: never starts one
    assert tracker.update(box, [0.9], [0], 0.1) == []  # new, unconfirmed
    assert [tb.track_id for tb in tracker.update(box + 2, [0.9], [0], 0.133)] == [1]  # 2nd hit: confirmed
    assert tracker.update(box + 500, [0.9], [0], 0.166)[0].predicted  # the confirmed one is held
    assert [tb.track_id for tb in tracker.update(box + 502, [0.9], [0], 0.2)] == [1, 2]  # the new one, 2nd hit


def test_low_scores_keep_a_tracked_object_but_not_a_lost_one():
    tracker = ByteTracker()
    box = np.array([[100.0, 100, 150, 200]])
    tracker.update(box, [0.9], [0], 0.0)
    for k in range(1, 6):  # half behind a gate: weak detections keep it matched, same id
        (tb,) = tracker.update(box + k, [0.2], [0], k / 30)
        assert tb.track_id == 1 and not tb.predicted and tb.score == pytest.approx(0.2)
    tracker.update(np.zeros((0, 4)), [], [], 6 / 30)
    (tb,) = tracker.update(box + 7, [0.2], [0], 7 / 30)  # lost: stage 2 takes only tracked tracks
    assert tb.predicted
    (tb,) = tracker.update(box + 8, [0.3], [1], 8 / 30)  # another class never matches
    assert tb.predicted and tb.cls == 0


def test_same_input_same_ids_and_reset():
    stream = moving_objects(7, n=10, frames=60, occlusions=OCCLUSIONS)
    first, second = run(stream), run(stream)
    assert [[(tb.track_id, tuple(tb.box), tb.predicted) for tb in r] for r in first] == \
           [[(tb.track_id, tuple(tb.box), tb.predicted) for tb in r] for r in second]
    tracker = ByteTracker()
    for (b, s, c, _), t in zip(stream.dets[:10], stream.times):
        tracker.update(b, s, c, t)
    tracker.reset()
    b, s, c, _ = stream.dets[0]
    assert [tb.track_id for tb in tracker.update(b, s, c, 100.0)] == [tb.track_id for tb in first[0]]
    assert all(np.array_equal(tb.box, b[np.flatnonzero((b == tb.box).all(1))[0]]) for tb in first[0])


def test_bad_inputs_are_user_errors():
    tracker = ByteTracker()
    tracker.update(np.zeros((0, 4)), [], [], 1.0)
    with pytest.raises(UserError, match="before the previous frame"):
        tracker.update(np.zeros((0, 4)), [], [], 0.5)
    with pytest.raises(UserError, match="finite number"):
        tracker.update(np.zeros((0, 4)), [], [], float("nan"))
    with pytest.raises(UserError, match="one score and one class per box"):
        tracker.update(np.zeros((2, 4)), [0.5], [0, 0], 2.0)
    with pytest.raises(UserError, match="hold_s"):
        TrackerConfig(hold_s=2.0)
    with pytest.raises(UserError, match="low"):
        TrackerConfig(low=0.6)
    zero = np.array([[10.0, 10, 10, 50], [20, 20, 60, 80]])  # a zero-width box is skipped, not a crash
    assert [tb.box.tolist() for tb in ByteTracker().update(zero, [0.9, 0.9], [0, 0], 0.0)] == [[20, 20, 60, 80]]


def test_box_iou():
    a = np.array([[0.0, 0, 10, 10], [0, 0, 0, 0]])
    b = np.array([[5.0, 0, 15, 10], [20, 20, 30, 30]])
    assert np.allclose(box_iou(a, b), [[50 / 150, 0], [0, 0]])


@pytest.mark.parametrize("seed", range(10))
def test_report_invariants_on_hard_streams(seed):
    """Crowded, noisy, often missed: ids sorted and unique per frame, one class per id, a matched box is one of
    the frame's detections (>= low), a held one is at most hold_s old."""
    cfg = TrackerConfig()
    stream = moving_objects(seed, n=30, frames=80, noise_px=6.0, miss_rate=0.3, low_rate=0.4, n_classes=3)
    cls_of = {}
    for (boxes, scores, _, _), report, t in zip(stream.dets, run(stream, cfg), stream.times):
        ids = [tb.track_id for tb in report]
        assert ids == sorted(set(ids))
        for tb in report:
            assert cls_of.setdefault(tb.track_id, tb.cls) == tb.cls
            if tb.predicted:
                assert 0 < tb.age_s <= cfg.hold_s
            else:
                hit = np.flatnonzero((boxes == tb.box).all(1))
                assert tb.age_s == 0.0 and len(hit) == 1 and scores[hit[0]] >= cfg.low
