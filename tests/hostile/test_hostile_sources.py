"""Issue 18, sources and weights: what OpenCV's VideoCapture cannot open, and names that are no weights
file, are refused in one line that names them and says what to do; nothing reaches OpenCV in a form
it crashes on (a ``str`` path that is not UTF-8 is a SIGSEGV in cv2).

The refusals run ``gnv2 predict`` in-process with file descriptors 1 and 2 captured (capfd: OpenCV's
own lines would show there); the non-UTF-8 video, the one that crashed the process, runs in a child
(harness.run_gnv2), where a segfault is an exit code and not the end of the test run.
"""

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from export_helpers import colour_finder_onnx
from harness import Result, assert_no_partial_files, assert_one_error, assert_unchanged, run_gnv2, snapshot

from gnv2.runtime.loader import open_predictor
from gnv2.utils.errors import UserError

TRAINED = "a .pt from `gnv2 train --model"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Weights, an image, a real video and every kind of file VideoCapture cannot open, in one folder."""
    root = tmp_path_factory.mktemp("inputs")
    colour_finder_onnx(root / "finder.onnx", imgsz=64)
    cv2.imwrite(str(root / "img.png"), np.zeros((64, 64, 3), np.uint8))
    writer = cv2.VideoWriter(str(root / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 64))
    for i in range(3):
        writer.write(np.full((64, 64, 3), 60 * i, np.uint8))
    writer.release()
    video = (root / "clip.avi").read_bytes()
    (root / "text.mp4").write_text("not a video\n")
    (root / "zero.avi").write_bytes(b"")
    (root / "header-only.avi").write_bytes(video[:300])
    (root / "half.avi").write_bytes(video[: len(video) // 2])
    (root / "folder.mp4").mkdir()
    os.mkfifo(root / "pipe.mp4")
    (root / os.fsdecode(b"t\xff.mp4")).write_bytes(b"not a video either")
    (root / os.fsdecode(b"caf\xe9.avi")).write_bytes(video)
    (root / "run" / "weights").mkdir(parents=True)
    (root / "run" / "weights" / "best.pt").write_bytes(b"")
    (root / "empty").mkdir()
    (root / "model.yaml").write_text("nc: 2\n")
    (root / "noext").write_bytes(b"\x00" * 16)
    (root / "model.tflite").write_bytes(b"\x00" * 16)
    return root


@pytest.fixture(autouse=True)
def elsewhere(tmp_path, monkeypatch):
    """Run from an empty folder: in the repository, ``gnv2`` is also the package's folder."""
    monkeypatch.chdir(tmp_path)


def predict_in_process(capfd, *argv):
    from gnv2.cli import main

    capfd.readouterr()
    code = main(["predict", *map(str, argv)])
    caught = capfd.readouterr()
    return Result(code, caught.out, caught.err)


def refused(capfd, inputs, tmp_path, weights, source, words, rc=2):
    """One ``gnv2 predict: error:`` line with ``words``; inputs byte-identical; no --out folder made."""
    before, out = snapshot(inputs), tmp_path / "out"
    result = predict_in_process(capfd, "--weights", weights, "--source", source, "--out", out)
    line = assert_one_error(result, "predict", *words, rc=rc)
    assert_unchanged(before, inputs)
    assert not out.exists()
    return line


NOT_WEIGHTS = {  # --weights (under the inputs folder unless a zoo name) -> words of the one error line
    "zoo-name": ("yolov8n", ["--weights yolov8n: a zoo model name (random weights", "gnv2 train --model yolov8n",
                             "runs/train/exp/weights/best.pt", "gnv2 convert"]),
    "zoo-alias": ("gnv2", ["--weights gnv2: a zoo model name", "gnv2 train --model gnv2"]),
    "zoo-variant": ("yolov8s-ghostnetv2-cbam", ["a zoo model name", "--model yolov8s-ghostnetv2-cbam"]),
    "model-yaml": ("{root}/model.yaml", ["model.yaml: a model YAML (an architecture with random weights", TRAINED]),
    "zoo-yaml": ("{repo}/gnv2/configs/models/yolov8.yaml", ["yolov8.yaml: a model YAML", TRAINED]),
    "run-folder": ("{root}/run", ["run: a folder, not a weights file (it holds", "run/weights/best.pt: give that"]),
    "empty-folder": ("{root}/empty", ["empty: a folder, not a weights file;", TRAINED]),
    "missing-no-suffix": ("{root}/nothing", ["nothing: no such file (nor a zoo model name)", TRAINED]),
    "file-no-suffix": ("{root}/noext", ["noext: unknown weights kind '(no suffix)'", "expected .onnx, .engine or .pt"]),
    "other-suffix": ("{root}/model.tflite", ["model.tflite: unknown weights kind '.tflite'", TRAINED]),
}


@pytest.mark.parametrize("case", list(NOT_WEIGHTS))
def test_a_name_that_is_no_weights_file_says_what_to_give(inputs, tmp_path, capfd, case):
    weights, words = NOT_WEIGHTS[case]
    weights = weights.format(root=inputs, repo=Path(__file__).resolve().parents[2])
    refused(capfd, inputs, tmp_path, weights, inputs / "img.png", words)


def test_val_gets_the_same_refusal(inputs):
    with pytest.raises(UserError, match=r"--weights yolov8n: a zoo model name .*expected a \.pt, \.onnx or OpenVINO \.xml"):
        open_predictor("yolov8n", "cpu")
    with pytest.raises(UserError, match=r"model\.yaml: a model YAML"):
        open_predictor(inputs / "model.yaml", "cpu")


NOT_OPENED = {  # --source (under the inputs folder) -> words of the one error line
    "missing-video": ("nothing.mp4", ["--source", "nothing.mp4: no such file or folder"]),
    "text-named-mp4": ("text.mp4", ["text.mp4: not a readable video"]),
    "zero-byte-avi": ("zero.avi", ["zero.avi: not a readable video"]),
    "header-only-avi": ("header-only.avi", ["header-only.avi: not a readable video"]),  # OpenCV's reader prints here
    "half-an-avi": ("half.avi", ["half.avi: not a readable video"]),  # cut mid-file: no index, OpenCV gives up
    "folder-named-mp4": ("folder.mp4", ["folder.mp4: no images"]),
    "fifo-named-mp4": ("pipe.mp4", ["pipe.mp4: not a regular file or folder"]),
    "not-utf8-text-mp4": (os.fsdecode(b"t\xff.mp4"), ["t%FF.mp4: not a readable video"]),
}


@pytest.mark.parametrize("case", list(NOT_OPENED))
def test_what_videocapture_cannot_open_is_one_line_naming_it(inputs, tmp_path, capfd, case):
    source, words = NOT_OPENED[case]
    refused(capfd, inputs, tmp_path, inputs / "finder.onnx", os.path.join(inputs, source), words)


def test_a_video_whose_name_is_not_utf8_is_read_not_crashed_on(inputs, tmp_path):
    """It segfaulted in cv2 (exit 139); it is opened through a symlink with a plain name instead."""
    out = tmp_path / "out"
    before = snapshot(inputs / "clip.avi")
    result = run_gnv2("predict", "--weights", inputs / "finder.onnx", "--source",
                      os.path.join(inputs, os.fsdecode(b"caf\xe9.avi")), "--out", out, cwd=tmp_path)
    assert result.rc == 0, result.err
    assert "Traceback" not in result.err and result.err_lines == [], result.err
    assert sorted(p.name for p in out.iterdir()) == ["caf%E9.json", "caf%E9.mp4"]
    records = json.loads((out / "caf%E9.json").read_text())
    assert [r["frame"] for r in records] == [0, 1, 2] and records[0]["image"] == "caf%E9.avi#0"
    assert_no_partial_files(out)
    assert_unchanged(before, inputs / "clip.avi")
    assert not list(Path("/tmp").glob("gnv2-source-*"))  # the symlink's folder is gone


@pytest.mark.parametrize("source, words", [
    ("rtsp://cam/li" + os.fsdecode(b"\xfe") + "ve", ["rtsp://cam/li%FEve: not valid UTF-8 text"]),
    ("videotestsrc ! " + os.fsdecode(b"\xfe") + " ! appsink", ["not valid UTF-8 text"]),
])
def test_a_url_or_pipeline_that_is_not_utf8_is_refused_before_opencv(inputs, tmp_path, capfd, source, words):
    refused(capfd, inputs, tmp_path, inputs / "finder.onnx", source, words)
