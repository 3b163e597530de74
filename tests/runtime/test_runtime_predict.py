"""`gnv2 predict` on an image, a folder and a video: annotated outputs plus JSON detections in frame pixels."""

import json

import cv2
import numpy as np
import pytest

from export_helpers import colour_finder_onnx, frame_with_objects, run_cli

PERSON, COW = (40, 60, 200, 300), (380, 150, 610, 330)


@pytest.fixture(scope="module")
def finder(tmp_path_factory):
    return colour_finder_onnx(tmp_path_factory.mktemp("finder") / "finder.onnx", imgsz=320)


def check_record(record, shape=(360, 640)):
    assert (record["height"], record["width"]) == shape
    names = [d["name"] for d in record["detections"]]
    assert names == ["person", "cow"]
    boxes = np.array([d["box"] for d in record["detections"]])
    np.testing.assert_allclose(boxes, [PERSON, COW], atol=3.0)


def test_predict_image_and_folder(finder, tmp_path, capsys):
    src = tmp_path / "src"
    src.mkdir()
    for i in range(3):
        cv2.imwrite(str(src / f"f{i}.png"), frame_with_objects(360, 640, PERSON, COW))
    code, out, err = run_cli(["predict", "--weights", finder, "--source", src, "--out", tmp_path / "dir"], capsys)
    assert code == 0, err
    assert "3 image(s), 6 detection(s)" in out
    for i in range(3):
        check_record(json.loads((tmp_path / "dir" / f"f{i}.json").read_text()))
        annotated = cv2.imread(str(tmp_path / "dir" / f"f{i}.jpg"))
        assert annotated.shape == (360, 640, 3)
        assert not np.array_equal(annotated, frame_with_objects(360, 640, PERSON, COW))  # boxes were drawn
    code, out, err = run_cli(["predict", "--weights", finder, "--source", src / "f0.png", "--out", tmp_path / "one"],
                             capsys)
    assert code == 0 and sorted(p.name for p in (tmp_path / "one").iterdir()) == ["f0.jpg", "f0.json"]


def test_predict_video(finder, tmp_path, capsys):
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 360))
    for _ in range(4):
        writer.write(frame_with_objects(360, 640, PERSON, COW))
    writer.release()
    code, out, err = run_cli(["predict", "--weights", finder, "--source", video, "--out", tmp_path / "v"], capsys)
    assert code == 0, err
    records = json.loads((tmp_path / "v" / "clip.json").read_text())
    assert [r["image"] for r in records] == [f"clip.avi#{i}" for i in range(4)]
    for r in records:
        check_record(r)
    assert (tmp_path / "v" / "clip.mp4").stat().st_size > 0


def test_predict_rejects_unknown_source(finder, tmp_path, capsys):
    bad = tmp_path / "notes.txt"
    bad.write_text("x")
    code, out, err = run_cli(["predict", "--weights", finder, "--source", bad, "--out", tmp_path / "o"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "not an image" in err


def test_predict_skips_a_zero_byte_frame_with_one_warning_and_writes_the_others(finder, tmp_path, capsys, caplog):
    src = tmp_path / "frames"
    src.mkdir()
    for i in (0, 2):
        cv2.imwrite(str(src / f"f{i}.png"), frame_with_objects(360, 640, PERSON, COW))
    (src / "f1.png").write_bytes(b"")  # a camera that died mid-write
    code, out, err = run_cli(["predict", "--weights", finder, "--source", src, "--out", tmp_path / "p"], capsys)
    assert code == 0, err
    assert "2 image(s), 4 detection(s)" in out
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["f0.jpg", "f0.json", "f2.jpg", "f2.json"]
    for i in (0, 2):
        check_record(json.loads((tmp_path / "p" / f"f{i}.json").read_text()))
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert warnings == [f"skipping {src / 'f1.png'}: zero-byte file"]
