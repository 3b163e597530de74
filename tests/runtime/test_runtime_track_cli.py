"""`gnv2 track` and `Detector.track`, the plumbing of issue 23: ids in every record of a synthetic clip, an
object kept in the mask (and marked predicted) through a dropout shorter than the hold, weak candidates
reaching the tracker without being reported, a live stream timed by the monotonic clock and keeping its
ids across a reconnect, and bad tracker settings as one-line errors.

The detectors are colour finders (tests/export_helpers.py): ONNX graphs that box the red (person) and the
green (cow) square of a frame. ``FadingFinder`` also sets each score from its square's brightness (0 when
the square is absent), so a test paints the score it wants: channel value v gives (v / 255 - 0.5) * 1.8.
"""

import json
import re
import time

import cv2
import numpy as np
import pytest
import torch
from torch import nn

import mjpeg_server
from export_helpers import ColourBoxFinder, colour_finder_onnx, run_cli
from gnv2.cli import build_parser
from gnv2.cli.key_value import command_parser, translate
from gnv2.runtime.detector import Detections, Detector, Tracks, dynamic_mask
from gnv2.runtime.sources import FrameReader, has_backend
from gnv2.runtime.track import draw_tracks, tracker_config
from gnv2.runtime.track_mask import tracked_mask, tracked_rects
from gnv2.runtime.tracker import TrackedBox, TrackerConfig
from gnv2.utils.errors import UserError
from hostile.harness import assert_one_error, run_gnv2

H, W, FPS = 96, 128, 10
SIDE = 20
BRIGHT, DIM = 255, 170  # scores 0.9 and 0.3: above --track-high, and between --track-low and high


class FadingFinder(nn.Module):
    """ColourBoxFinder's boxes; class c's score is (brightest pixel of its square - 0.5) * 1.8, 0 without one."""

    def __init__(self):
        super().__init__()
        self.finder = ColourBoxFinder()

    def forward(self, x):
        peaks = []
        for c in (0, 1):
            hit = (x[:, c] > 0.5) & (x[:, 1 - c] < 0.5)
            peaks.append(torch.where(hit, x[:, c], torch.zeros_like(x[:, c])).amax((1, 2)))
        score = ((torch.stack(peaks, 1) - 0.5) * 1.8).clamp(min=0)  # (B, 2)
        return torch.cat([self.finder(x)[:, :4], score[:, :, None] * torch.eye(2, dtype=x.dtype)], 1)


@pytest.fixture(scope="module")
def finder(tmp_path_factory):
    return colour_finder_onnx(tmp_path_factory.mktemp("finder") / "finder.onnx", imgsz=64)


@pytest.fixture(scope="module")
def fading(tmp_path_factory):
    return colour_finder_onnx(tmp_path_factory.mktemp("fading") / "fading.onnx", imgsz=64, model=FadingFinder())


def person_box(i):
    """Frame i's red square: 4 px right per frame."""
    return (8 + 4 * i, 12, 8 + 4 * i + SIDE, 12 + SIDE)


def cow_box(i):
    """Frame i's green square: 3 px down per frame."""
    return (90, 8 + 3 * i, 90 + SIDE, 8 + 3 * i + SIDE)


def scene(i, person=BRIGHT, cow=BRIGHT):
    """Frame i with the person and the cow square at channel values ``person``, ``cow`` (0: absent)."""
    frame = np.full((H, W, 3), 30, np.uint8)
    for box, value, channel in ((person_box(i), person, 2), (cow_box(i), cow, 1)):
        if value:
            x1, y1, x2, y2 = box
            frame[y1:y2, x1:x2] = 0
            frame[y1:y2, x1:x2, channel] = value
    return frame


def write_video(path, frames):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (W, H))
    for frame in frames:
        writer.write(frame)
    writer.release()
    return path


def jsonl(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def covered(mask, box):
    """Share of the pixels of ``box`` that ``mask`` rejects."""
    x1, y1, x2, y2 = box
    return float((mask[y1:y2, x1:x2] == 255).mean())


def test_track_cli_writes_one_id_per_object_into_every_record(finder, tmp_path, capsys):
    clip = write_video(tmp_path / "clip.avi", [scene(i) for i in range(12)])
    code, out, err = run_cli(["track", "--weights", finder, "--source", clip, "--out", tmp_path / "o"], capsys)
    assert code == 0, err
    assert out.startswith("12 frame(s), 2 track(s)")
    text = (tmp_path / "o" / "clip.jsonl").read_text()
    assert text.endswith("\n") and len(text.splitlines()) == 12
    records = jsonl(tmp_path / "o" / "clip.jsonl")
    assert [r["frame"] for r in records] == list(range(12))
    assert [r["t"] for r in records] == pytest.approx([i / FPS for i in range(12)])
    for i, r in enumerate(records):
        assert (r["image"], r["height"], r["width"]) == (f"clip.avi#{i}", H, W)
        assert {t["id"]: t["name"] for t in r["tracks"]} == {1: "person", 2: "cow"}  # same object, same id
        assert not any(t["predicted"] or t["age_s"] for t in r["tracks"])
        boxes = {t["name"]: t["box"] for t in r["tracks"]}
        np.testing.assert_allclose(boxes["person"], person_box(i), atol=3.0)  # JPEG edges, a 64 px model
        np.testing.assert_allclose(boxes["cow"], cow_box(i), atol=3.0)
        assert [d["name"] for d in r["detections"]] == ["person", "cow"]
        assert len(r["mask"]) == 2  # the two boxes grown by 8 px, as dynamic_mask's rectangles
        for rect, box in zip(sorted(r["mask"]), sorted(b for b in boxes.values())):
            np.testing.assert_allclose(rect, [box[0] - 8, box[1] - 8, box[2] + 8, box[3] + 8], atol=1.0)
    cap = cv2.VideoCapture(str(tmp_path / "o" / "clip.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 12
    ok, first = cap.read()
    cap.release()
    assert ok and first.shape == (H, W, 3) and not (tmp_path / "o" / "clip.part.mp4").exists()


def test_a_dropout_shorter_than_the_hold_stays_in_the_mask_and_is_marked_predicted(fading, tmp_path, capsys):
    # the person square is gone in frames 5 and 6: 0.2 s at 10 FPS, under the 0.5 s hold
    gone = (5, 6)
    frames = [scene(i, person=0 if i in gone else BRIGHT) for i in range(10)]
    det = Detector(fading)
    for i, frame in enumerate(frames):
        tr = det.track(frame, t=i / FPS)
        person = [tb for tb in tr.tracked if tr.names[tb.cls] == "person"]
        assert [tb.track_id for tb in person] == [1], i
        assert person[0].predicted == (i in gone)
        assert covered(tr.mask, person_box(i)) == 1.0, i  # the predicted box moved on with the square
        plain = dynamic_mask(tr.detections, frame.shape)
        assert covered(plain, person_box(i)) == (0.0 if i in gone else 1.0)  # the hole tracking fills
        # the rule the C++ replay shares (track_mask): the tracks and the deploy-conf detections
        shared = tracked_mask(tr.tracked, frame.shape, tr.names, detections=tr.detections)
        np.testing.assert_array_equal(tr.mask, shared)
        rects = tracked_rects(tr.tracked, tr.names, detections=tr.detections)
        assert sorted(map(tuple, tr.rects)) == sorted(set(map(tuple, rects)))  # less a matched track's repeat

    clip = write_video(tmp_path / "gap.avi", frames)
    code, _, err = run_cli(["track", "--weights", fading, "--source", clip, "--out", tmp_path / "o"], capsys)
    assert code == 0, err
    for i, r in enumerate(jsonl(tmp_path / "o" / "gap.jsonl")):
        person = [t for t in r["tracks"] if t["name"] == "person"]
        assert [(t["id"], t["predicted"]) for t in person] == [(1, i in gone)], i
        assert person[0]["age_s"] == pytest.approx({5: 0.1, 6: 0.2}.get(i, 0.0))
        assert ("person" in [d["name"] for d in r["detections"]]) == (i not in gone)
        x1, y1, x2, y2 = person_box(i)
        assert any(m[0] <= x1 and m[1] <= y1 and m[2] >= x2 and m[3] >= y2 for m in r["mask"]), i


def test_a_hold_of_zero_leaves_the_hole(fading):
    det = Detector(fading, tracker=tracker_config(mask_hold=0))
    det.track(scene(0), t=0.0)
    det.track(scene(1), t=0.1)
    tr = det.track(scene(2, person=0), t=0.2)
    assert [tr.names[tb.cls] for tb in tr.tracked] == ["cow"] and covered(tr.mask, person_box(2)) == 0.0


def test_candidates_between_track_low_and_conf_reach_the_tracker_but_are_not_detections(fading):
    det = Detector(fading, conf=0.4)  # the dim square scores 0.3: under conf, over the tracker's low 0.1
    first = det.track(scene(0), t=0.0)
    assert first.ids == [1, 2] and len(first.detections) == 2
    for i in range(1, 4):
        tr = det.track(scene(i, person=DIM), t=i / FPS)
        assert tr.detections.labels == ["cow"]  # reported: the deploy conf only
        person = [tb for tb in tr.tracked if tb.track_id == 1]
        assert len(person) == 1 and not person[0].predicted  # matched in ByteTrack's low-score stage
        assert person[0].score == pytest.approx(0.3, abs=0.02)
        np.testing.assert_allclose(person[0].box, person_box(i), atol=2.0)
        assert covered(tr.mask, person_box(i)) == 1.0
    det.reset_tracks()
    tr = det.track(scene(0, person=DIM), t=0.0)  # a weak detection starts no track and is no detection
    assert [tr.names[tb.cls] for tb in tr.tracked] == ["cow"] and tr.detections.labels == ["cow"]


@pytest.mark.skipif(not has_backend(cv2.CAP_FFMPEG), reason="this OpenCV build has no FFmpeg backend for http://")
def test_a_live_stream_is_timed_by_the_monotonic_clock_and_keeps_its_ids_across_a_reconnect(finder):
    det = Detector(finder, tracker=TrackerConfig(buffer_s=60.0))  # a buffer no reconnect on a busy machine outlasts
    before = time.monotonic()
    with mjpeg_server.MjpegCamera([3, 5]) as camera:  # the first connection closes after 3 frames
        reader = FrameReader(camera.url, reconnect=3, timeout=5.0, sleep=lambda s: None)
        results = list(det.stream(reader, max_frames=6, track=True))
    after = time.monotonic()
    assert [r.index for r in results] == list(range(6))
    times = [r.tracks.t for r in results]
    assert before <= times[0] and times == sorted(times) and times[-1] <= after
    for r in results:
        assert r.tracks.ids == [1, 2] and not any(tb.predicted for tb in r.tracks.tracked)
        np.testing.assert_array_equal(r.mask, r.tracks.mask)
        np.testing.assert_allclose(r.tracks.tracked[0].box, mjpeg_server.person_box(r.index), atol=3.0)


def test_the_video_draws_a_predicted_box_dashed_and_a_matched_one_solid():
    names = ["person", "cow"]
    tracked = [TrackedBox(1, np.array([10.0, 40.0, 60.0, 80.0]), 0.9, 0, False, 0.0),
               TrackedBox(2, np.array([70.0, 40.0, 120.0, 80.0]), 0.8, 1, True, 0.2)]
    empty = Detections(np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64), names)
    tracks = Tracks(tracked, empty, np.zeros((H, W), np.uint8), np.zeros((0, 4), np.int64), 0.0, names)
    frame = np.zeros((H, W, 3), np.uint8)
    drawn = draw_tracks(frame, tracks)
    bottom = drawn[80, :].any(1)  # the bottom edges (the labels sit above the top ones)
    assert bottom[14:57].all()  # solid
    assert 0.3 < bottom[74:117].mean() < 0.8  # dashes and gaps
    assert not frame.any()  # drawn on a copy


def test_track_key_values_parse_like_the_flags():
    parser = build_parser()
    argv = ["model=w.onnx", "source=0", "track_low=0.2", "mask-hold=0.3", "max_frames=5"]
    got = vars(parser.parse_args(["track"] + translate(argv, command_parser(parser, "track"))))
    want = vars(parser.parse_args(["track", "--weights", "w.onnx", "--source", "0", "--track-low", "0.2",
                                   "--mask-hold", "0.3", "--max-frames", "5"]))
    assert got == want and (got["track_low"], got["mask_hold"], got["out"]) == (0.2, 0.3, "runs/track")


@pytest.mark.parametrize("flags, words", [
    (["--mask-hold", "-1"], ["--mask-hold -1.0", "seconds >= 0"]),
    (["--track-low", "0.6", "--track-high", "0.5"], ["--track-low 0.6 is above --track-high 0.5"]),
])
def test_bad_tracker_flags_are_one_line_and_write_nothing(finder, tmp_path, flags, words):
    clip = write_video(tmp_path / "clip.avi", [scene(0)])
    result = run_gnv2("track", "--weights", finder, "--source", clip, "--out", tmp_path / "o", *flags)
    assert_one_error(result, "track", *words)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("settings, message", [
    ({"mask_hold": 2, "track_buffer": 1}, "--mask-hold 2 s is longer than --track-buffer 1 s"),
    ({"track_buffer": 0}, "--track-buffer 0: must be a number > 0"),
    ({"mask_hold": float("nan")}, "--mask-hold nan: must be a number of seconds >= 0"),
    ({"track_high": 1.5}, "--track-high 1.5: must be a number between 0 and 1"),
])
def test_bad_tracker_settings_name_their_flag(settings, message):
    with pytest.raises(UserError, match=re.escape(message)):
        tracker_config(**settings)
