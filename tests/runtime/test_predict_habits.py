"""`gnv2 predict` as a reference user runs it (issue 21): a line per image or frame and a speed line,
save_txt / save_conf, classes, agnostic_nms, device, half, and a new run folder per run
(project / name / exist_ok), in both the --flag and the key=value spelling."""

import json
import re

import cv2
import numpy as np
import pytest
import torch

from export_helpers import colour_finder_onnx, frame_with_objects, run_cli
from gnv2.models import build_model
from gnv2.models.io import save_weights

H, W = 360, 640
PERSON, COW = (40, 60, 200, 300), (380, 150, 610, 330)
LINE = re.compile(r"^image (\d)/3 .*f(\d)\.png: 640x360, 1 person, 1 cow, \d+\.\d ms$")
SPEED = re.compile(r"^speed: \d+\.\d ms preprocess, \d+\.\d ms inference, \d+\.\d ms postprocess per image at 320x320$")


@pytest.fixture(scope="module")
def finder(tmp_path_factory):
    return colour_finder_onnx(tmp_path_factory.mktemp("finder") / "finder.onnx", imgsz=320)


@pytest.fixture()
def frames(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for i in range(3):
        cv2.imwrite(str(src / f"f{i}.png"), frame_with_objects(H, W, PERSON, COW))
    return src


def names_in(out_dir):
    return [d["name"] for d in json.loads((out_dir / "f0.json").read_text())["detections"]]


def test_a_line_per_image_then_the_speed_line(finder, frames, tmp_path, capsys):
    code, out, err = run_cli(["predict", f"model={finder}", f"source={frames}", f"out={tmp_path / 'o'}"], capsys)
    assert code == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 5, lines
    for k, line in enumerate(lines[:3]):
        m = LINE.match(line)
        assert m and m.groups() == (str(k + 1), str(k)), line
    assert SPEED.match(lines[3]), lines[3]
    assert lines[4] == f"3 image(s), 6 detection(s) -> {tmp_path / 'o'}"


def test_a_line_per_video_frame(finder, tmp_path, capsys):
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
    for _ in range(4):
        writer.write(frame_with_objects(H, W, PERSON, COW))
    writer.release()
    code, out, err = run_cli(["predict", "--weights", finder, "--source", video, "--out", tmp_path / "v", "--save-txt"],
                             capsys)
    assert code == 0, err
    lines = out.strip().splitlines()
    assert [line.split(":")[0] for line in lines[:4]] == [f"frame {i}/4 clip.avi#{i - 1}" for i in range(1, 5)]
    assert all(", 1 person, 1 cow, " in line for line in lines[:4]) and SPEED.match(lines[4])
    assert sorted(p.name for p in (tmp_path / "v" / "labels").iterdir()) == [f"clip_{i}.txt" for i in range(4)]


def yolo_row(box, cls):
    x1, y1, x2, y2 = box
    return [cls, (x1 + x2) / 2 / W, (y1 + y2) / 2 / H, (x2 - x1) / W, (y2 - y1) / H]


@pytest.mark.parametrize("save_conf", [False, True])
def test_save_txt_writes_yolo_labels(finder, frames, tmp_path, capsys, save_conf):
    argv = ["predict", "--weights", finder, "--source", frames, "--out", tmp_path / "o", "--save-txt"]
    code, _, err = run_cli(argv + (["save_conf=true"] if save_conf else []), capsys)
    assert code == 0, err
    labels = tmp_path / "o" / "labels"
    assert sorted(p.name for p in labels.iterdir()) == ["f0.txt", "f1.txt", "f2.txt"]
    rows = np.array([[float(v) for v in line.split()] for line in (labels / "f1.txt").read_text().splitlines()])
    assert rows.shape == (2, 6 if save_conf else 5)
    want = np.array([yolo_row(PERSON, 0), yolo_row(COW, 1)])
    np.testing.assert_array_equal(rows[:, 0], [0, 1])
    np.testing.assert_allclose(rows[:, 1:5], want[:, 1:], atol=3 / H)  # within 3 px
    if save_conf:
        np.testing.assert_allclose(rows[:, 5], [0.9, 0.8], atol=1e-6)


@pytest.mark.parametrize("argv, kept", [(["--classes", "cow"], ["cow"]), (["classes=0"], ["person"]),
                                        (["classes=[0,1]"], ["person", "cow"]), (["--classes", "cow", "0"],
                                                                                ["person", "cow"])])
def test_classes_keep_only_those(finder, frames, tmp_path, capsys, argv, kept):
    code, out, err = run_cli(["predict", "--weights", finder, "--source", frames / "f0.png", "--out", tmp_path / "o"]
                             + argv, capsys)
    assert code == 0, err
    assert names_in(tmp_path / "o") == kept


def test_agnostic_nms_suppresses_across_classes(finder, tmp_path, capsys):
    frame = np.full((H, W, 3), 30, np.uint8)
    for x in range(100, 300, 16):  # interleaved red and green stripes: two boxes of IoU ~0.96
        frame[50:250, x:x + 8] = (0, 0, 255)
        frame[50:250, x + 8:x + 16] = (0, 255, 0)
    cv2.imwrite(str(tmp_path / "f0.png"), frame)
    counts = {}
    for flag in ([], ["agnostic_nms=true"]):
        code, _, err = run_cli(["predict", "--weights", finder, "--source", tmp_path / "f0.png", "--out",
                                tmp_path / f"o{len(flag)}"] + flag, capsys)
        assert code == 0, err
        counts[len(flag)] = names_in(tmp_path / f"o{len(flag)}")
    assert counts == {0: ["person", "cow"], 1: ["person"]}  # the lower-scoring cow box suppressed


@pytest.fixture(scope="module")
def tiny_pt(tmp_path_factory):
    path = tmp_path_factory.mktemp("pt") / "tiny.pt"
    torch.manual_seed(0)
    save_weights(build_model("yolov8n", names=["person", "cow"]), path)
    return path


def test_device_cpu_runs_and_half_on_cpu_is_one_line(finder, tiny_pt, frames, tmp_path, capsys):
    code, out, err = run_cli(["predict", "--weights", tiny_pt, "--source", frames / "f0.png", "--out", tmp_path / "a",
                              "--device", "cpu", "--imgsz", "64"], capsys)
    assert code == 0 and (tmp_path / "a" / "f0.json").is_file(), err
    code, out, err = run_cli(["predict", "--weights", finder, "--source", frames / "f0.png", "--out", tmp_path / "b",
                              "device=cpu"], capsys)
    assert code == 0 and names_in(tmp_path / "b") == ["person", "cow"], err
    if torch.cuda.is_available():
        pytest.skip("the CPU refusal of --half is for machines without CUDA")
    code, out, err = run_cli(["predict", "--weights", tiny_pt, "--source", frames / "f0.png", "--out", tmp_path / "c",
                              "half=true"], capsys)
    assert code == 3 and len(err.strip().splitlines()) == 1 and "needs a CUDA device" in err, err
    code, out, err = run_cli(["predict", "--weights", finder, "--source", frames / "f0.png", "--out", tmp_path / "d",
                              "--half"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "onnx-fp16" in err, err
    assert not (tmp_path / "c").exists() and not (tmp_path / "d").exists()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="FP16 inference needs a CUDA device")
def test_half_on_cuda_runs(tiny_pt, frames, tmp_path, capsys):
    code, out, err = run_cli(["predict", "--weights", tiny_pt, "--source", frames / "f0.png", "--out", tmp_path / "h",
                              "--device", "cuda", "--half", "--imgsz", "64"], capsys)
    assert code == 0, err


def test_a_new_run_folder_per_run(finder, frames, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        code, out, err = run_cli(["predict", "--weights", finder, "--source", frames / "f0.png"], capsys)
        assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "runs" / "predict").iterdir()) == ["exp", "exp2"]
    assert out.strip().endswith("-> runs/predict/exp2")
    for argv in (["project=mine", "name=barn"], ["--project", "mine", "--name", "barn"],
                 ["--project", "mine", "--name", "barn", "exist_ok=true"]):
        code, out, err = run_cli(["predict", "--weights", finder, "--source", frames / "f0.png"] + argv, capsys)
        assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == ["barn", "barn2"]
    code, out, err = run_cli(["predict", "--weights", finder, "--source", frames / "f0.png", "--out", "o",
                              "--name", "x"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--project/--name" in err, err
