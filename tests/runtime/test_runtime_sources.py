"""Live sources: `gnv2 predict --source` and `Detector.stream` over a video file and a cv2.VideoCapture URL
(an MJPEG-over-HTTP camera on 127.0.0.1 started by the test), per-frame records that say which frame they
came from, a dropped connection reported and reopened, Ctrl-C leaving valid files, and one-line errors
for sources that never open. The detector is the colour finder (boxes by construction), and frame i's
person box is shifted by a known amount, so each record is checked against its own frame."""

import json
import os
import signal
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from export_helpers import colour_finder_onnx, run_cli
from gnv2.runtime.detector import Detector, dynamic_mask
from gnv2.runtime.sources import FrameReader, classify_source, has_backend
from gnv2.utils.errors import UserError
from mjpeg_server import COW, H, W, MjpegCamera, closed_port_url, frame, person_box

needs_ffmpeg = pytest.mark.skipif(not has_backend(cv2.CAP_FFMPEG),
                                  reason="this OpenCV build has no FFmpeg videoio backend, which reads http:// streams")
STREAM_STEM = "http_127.0.0.1_{port}_stream"


@pytest.fixture(scope="module")
def finder(tmp_path_factory):
    return colour_finder_onnx(tmp_path_factory.mktemp("finder") / "finder.onnx", imgsz=64)


def check_frame_record(record, i, name):
    """Record i is frame i's: its index, name, size, and the person box where frame i has it."""
    assert (record["frame"], record["image"], record["height"], record["width"]) == (i, name, H, W)
    assert [d["name"] for d in record["detections"]] == ["person", "cow"]
    boxes = np.array([d["box"] for d in record["detections"]])
    np.testing.assert_allclose(boxes, [person_box(i), COW], atol=3.0)  # JPEG edges, a 64 px model


def jsonl(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


def video_frames(path):
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def write_video(path, n):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
    for i in range(n):
        writer.write(frame(i))
    writer.release()
    return path


def test_sources_are_classified_as_typed(tmp_path):
    video, image = write_video(tmp_path / "clip.avi", 1), tmp_path / "f.png"
    cv2.imwrite(str(image), frame(0))
    kinds = {"0": "camera", "12": "camera", "rtsp://cam/live": "url", "HTTPS://cam:8443/x": "url",
             "videotestsrc num-buffers=5 ! videoconvert ! appsink": "gstreamer", str(tmp_path): "folder",
             str(video): "video", str(image): "image"}
    assert {s: classify_source(s).kind for s in kinds} == kinds
    assert [classify_source(s).live for s in ("0", "rtsp://c/x", "a ! appsink", str(video))] == [True] * 3 + [False]
    secret = classify_source("rtsp://admin:hunter2@10.0.0.7:554/h264?channel=1")
    assert secret.shown == "rtsp://***@10.0.0.7:554/h264?channel=***" and secret.stem == "rtsp_10.0.0.7_554_h264"
    assert (classify_source("0").stem, classify_source(str(video)).stem) == ("camera0", "clip")
    with pytest.raises(UserError, match=r"--source ftp://\*\*\*@h/x: unsupported URL scheme 'ftp'"):
        classify_source("ftp://me:pw@h/x")
    with pytest.raises(UserError, match="no such file or folder"):
        classify_source(tmp_path / "nothing.mp4")


def test_predict_reads_a_video_file_frame_by_frame(finder, tmp_path, capsys):
    video = write_video(tmp_path / "clip.avi", 5)
    code, out, err = run_cli(["predict", "--weights", finder, "--source", video, "--out", tmp_path / "o",
                              "--max-frames", "3"], capsys)
    assert code == 0, err
    records = json.loads((tmp_path / "o" / "clip.json").read_text())
    assert len(records) == 3
    for i, r in enumerate(records):
        check_frame_record(r, i, f"clip.avi#{i}")
    summary = out.strip().splitlines()[-1]  # after a line per frame and the speed line (issue 21)
    assert summary.startswith("3 frame(s), 6 detection(s), ") and " FPS -> " in summary
    assert video_frames(tmp_path / "o" / "clip.mp4") == 3


def test_vid_stride_keeps_every_nth_frame_with_its_own_index(finder, tmp_path, capsys):
    video = write_video(tmp_path / "clip.avi", 10)
    code, out, err = run_cli(["predict", "--weights", finder, "--source", video, "--out", tmp_path / "o",
                              "vid_stride=3"], capsys)
    assert code == 0, err
    records = json.loads((tmp_path / "o" / "clip.json").read_text())
    assert [r["frame"] for r in records] == [0, 3, 6, 9]
    for r in records:  # each record is the frame it names, not the next one read
        check_frame_record(r, r["frame"], f"clip.avi#{r['frame']}")
    written = cv2.VideoCapture(str(tmp_path / "o" / "clip.mp4"))
    assert written.get(cv2.CAP_PROP_FPS) == pytest.approx(10 / 3, rel=0.01)  # plays in the source's time
    written.release()
    assert video_frames(tmp_path / "o" / "clip.mp4") == 4
    reader = FrameReader(video, vid_stride=4).open()
    assert (reader.kept_total, reader.out_fps) == (3, 2.5)
    reader.close()
    tracked = list(Detector(finder).stream(video, track=True, vid_stride=4))
    assert [(r.index, r.tracks.t) for r in tracked] == [(0, 0.0), (4, 0.4), (8, 0.8)]  # the tracker's clock: index / fps


def test_vid_stride_takes_every_nth_image_of_a_folder(finder, tmp_path, capsys):
    """An image sequence (how SLAM data sets store a recording) is strided as a video is, indices kept."""
    frames = tmp_path / "seq"
    frames.mkdir()
    for i in range(7):
        cv2.imwrite(str(frames / f"{i:06d}.png"), frame(i))
    code, _, err = run_cli(["predict", "--weights", finder, "--source", frames, "--out", tmp_path / "o",
                            "--vid-stride", "3"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "o").glob("*.json")) == ["000000.json", "000003.json", "000006.json"]
    for i in (0, 3, 6):  # each one the detections of its own image
        record = json.loads((tmp_path / "o" / f"{i:06d}.json").read_text())
        check_frame_record(dict(record, frame=i), i, record["image"])
    tracked = list(Detector(finder).stream(frames, track=True, vid_stride=3))
    assert [(r.index, r.tracks.t) for r in tracked] == [(0, 0.0), (3, 0.12), (6, 0.24)]  # a folder: 25 FPS
    with pytest.raises(UserError, match="--vid-stride 0: must be >= 1"):
        FrameReader(frames, vid_stride=0)


@needs_ffmpeg
def test_predict_reads_an_http_mjpeg_stream(finder, tmp_path, capsys):
    with MjpegCamera([None]) as camera:
        code, out, err = run_cli(["predict", "--weights", finder, "--source", camera.url, "--out", tmp_path / "o",
                                  "--max-frames", "6"], capsys)
    assert code == 0, err
    stem = STREAM_STEM.format(port=camera.url.split(":")[2].split("/")[0])
    records = jsonl(tmp_path / "o" / f"{stem}.jsonl")
    assert len(records) == 6
    for i, r in enumerate(records):
        check_frame_record(r, i, f"{stem}#{i}")
    assert [r["time"] for r in records] == sorted(r["time"] for r in records)
    summary = out.strip().splitlines()[-1]  # after a line per frame and the speed line (issue 21)
    assert summary.startswith("6 frame(s), 12 detection(s), ") and " FPS -> " in summary
    assert video_frames(tmp_path / "o" / f"{stem}.mp4") == 6
    assert camera.connections == 1


@needs_ffmpeg
def test_a_dropped_connection_is_reported_and_reopened(finder, tmp_path, capsys, caplog):
    with MjpegCamera([3, 5]) as camera:  # the first connection closes after 3 frames
        code, out, err = run_cli(["predict", "--weights", finder, "--source", camera.url, "--out", tmp_path / "o",
                                  "--max-frames", "7"], capsys)
    assert code == 0, err
    records = jsonl(next((tmp_path / "o").glob("*.jsonl")))
    assert [r["frame"] for r in records] == list(range(7))
    for i, r in enumerate(records):  # no frame lost or repeated across the reconnect
        check_frame_record(r, i, r["image"])
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert warnings == [f"{camera.url}: no frame after 3 frame(s) (connection lost?); reopening, up to 5 tries",
                        f"{camera.url}: reopened (try 1 of 5)"]
    assert camera.connections == 2


@needs_ffmpeg
def test_a_source_that_stays_gone_ends_after_bounded_doubling_waits(finder):
    waits = []
    with MjpegCamera([2]) as camera:
        reader = FrameReader(camera.url, reconnect=6, timeout=2.0, sleep=lambda s: (waits.append(s), camera.close()))
        results = list(Detector(finder).stream(reader))
    assert [r.index for r in results] == [0, 1]
    assert waits == [0.5, 1.0, 2.0, 4.0, 8.0, 8.0]  # doubling, capped at 8 s
    assert reader.cap is None  # released


@needs_ffmpeg
def test_stream_yields_detections_and_the_dynamic_mask_per_frame(finder):
    with MjpegCamera([None]) as camera:
        results = list(Detector(finder).stream(camera.url, max_frames=4, timeout=2.0))
    assert [r.index for r in results] == [0, 1, 2, 3]
    for r in results:
        assert r.frame.shape == (H, W, 3) and r.detections.labels == ["person", "cow"]
        np.testing.assert_array_equal(r.mask, dynamic_mask(r.detections, r.frame.shape))
        x1, y1, x2, y2 = person_box(r.index)
        assert r.mask[y1:y2, x1:x2].all() and not r.mask[:, 52:72].any()  # boxes + 8 px, not the gap between


def test_stream_masks_only_classes_the_model_has(tmp_path):
    other = Detector(colour_finder_onnx(tmp_path / "other.onnx", imgsz=64, names=("sheep", "dog")))
    video = write_video(tmp_path / "clip.avi", 2)
    results = list(other.stream(video))
    assert len(results) == 2 and len(results[0].detections) == 2 and not any(r.mask.any() for r in results)
    with pytest.raises(UserError, match=r"\['horse'\] are not among the model's classes"):
        next(other.stream(video, classes=("horse",)))


def test_ctrl_c_mid_video_writes_what_it_has_and_exits_130(finder, tmp_path, capsys, monkeypatch):
    video = write_video(tmp_path / "clip.avi", 6)
    calls, detect = [], Detector.__call__

    def interrupt_on_the_fourth_frame(self, frame):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return detect(self, frame)

    monkeypatch.setattr(Detector, "__call__", interrupt_on_the_fourth_frame)
    code, out, err = run_cli(["predict", "--weights", finder, "--source", video, "--out", tmp_path / "o"], capsys)
    assert code == 130 and "3 frame(s), 6 detection(s)" in out and "(interrupted)" in out
    records = json.loads((tmp_path / "o" / "clip.json").read_text())
    assert [r["frame"] for r in records] == [0, 1, 2]
    assert video_frames(tmp_path / "o" / "clip.mp4") == 3


def finished_lines(folder):
    """Lines written so far; 0 while the file is missing or mid-write (the presser thread must never die,
    else the endless stream below is never interrupted)."""
    try:
        files = list(Path(folder).glob("*.jsonl"))
        return files[0].read_bytes().count(b"\n") if files else 0
    except OSError:
        return 0


@needs_ffmpeg
def test_sigint_mid_stream_leaves_valid_results(finder, tmp_path, capsys):
    """A real Ctrl-C (SIGINT to this process) while `gnv2 predict` reads an endless stream."""
    out, done = tmp_path / "o", threading.Event()

    def press_ctrl_c_after_three_frames():
        deadline = time.monotonic() + 60
        try:
            while not done.is_set() and time.monotonic() < deadline and finished_lines(out) < 3:
                time.sleep(0.05)
        finally:  # whatever happened above, the stream is interrupted
            if not done.is_set():
                os.kill(os.getpid(), signal.SIGINT)
            if not done.wait(60):  # Ctrl-C did not stop it: end the stream so the test fails, never hangs
                camera.close()

    # Python's own Ctrl-C handler, as a fresh `gnv2 predict` process has it: a native library an earlier test
    # loaded into this shared pytest process can replace it (seen once in the whole suite, never alone)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    with MjpegCamera([None], interval=0.05) as camera:
        presser = threading.Thread(target=press_ctrl_c_after_three_frames)
        presser.start()
        try:
            code, stdout, err = run_cli(["predict", "--weights", finder, "--source", camera.url, "--out", out], capsys)
        finally:
            done.set()
            presser.join()
            signal.signal(signal.SIGINT, previous)
    assert code == 130, err
    records = jsonl(next(out.glob("*.jsonl")))
    assert len(records) >= 3 and [r["frame"] for r in records] == list(range(len(records)))
    assert f"{len(records)} frame(s)" in stdout and "FPS" in stdout and "(interrupted)" in stdout
    assert abs(video_frames(next(out.glob("*.mp4"))) - len(records)) <= 1  # Ctrl-C may fall between the two


@needs_ffmpeg
def test_a_stream_that_never_opens_is_one_line_naming_it(finder, tmp_path, capsys):
    url = closed_port_url().replace("http://", "http://robot:hunter2@")
    code, out, err = run_cli(["predict", "--weights", finder, "--source", url, "--out", tmp_path / "o"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "could not open the stream" in err and url.replace("robot:hunter2@", "***@") in err
    assert "hunter2" not in err and not (tmp_path / "o").exists()


def test_a_camera_that_is_not_there_is_one_line(finder, tmp_path, capsys):
    code, out, err = run_cli(["predict", "--weights", finder, "--source", "63", "--out", tmp_path / "o"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "camera 63 could not be opened" in err


def test_a_gstreamer_pipeline_runs_or_is_refused_for_want_of_the_backend(finder, tmp_path, capsys):
    pipeline = f"videotestsrc num-buffers=4 ! video/x-raw,width={W},height={H} ! videoconvert ! appsink"
    code, out, err = run_cli(["predict", "--weights", finder, "--source", pipeline, "--out", tmp_path / "o",
                              "--reconnect", "0"], capsys)
    if has_backend(cv2.CAP_GSTREAMER):
        assert code == 0, err
        assert [r["frame"] for r in jsonl(tmp_path / "o" / "gstreamer.jsonl")] == [0, 1, 2, 3]
    else:
        assert code == 3 and len(err.strip().splitlines()) == 1 and "no GStreamer backend" in err


@pytest.mark.parametrize("flag, value, message", [("--max-frames", "0", "--max-frames 0: must be >= 1"),
                                                  ("--reconnect", "-1", "--reconnect -1: must be >= 0")])
def test_bad_stream_flags_are_one_line_before_anything_is_written(finder, tmp_path, capsys, flag, value, message):
    video = write_video(tmp_path / "clip.avi", 1)
    code, out, err = run_cli(["predict", "--weights", finder, "--source", video, "--out", tmp_path / "o", flag, value],
                             capsys)
    assert code == 2 and err.strip().splitlines() == [f"gnv2 predict: error: {message}"]
    assert not (tmp_path / "o").exists()
