"""``gnv2.Model`` (issue 21): one object with train / val / predict / export, built from a zoo name, a model
YAML or weights, each verb returning what the function behind it (the CLI's) returns."""

import json
import sys
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

import gnv2
from gnv2.runtime.detector import Detections

TINY = dict(imgsz=64, batch=4, nbs=4, workers=0, epochs=1, warmup_epochs=0, close_mosaic=0, plots=False,
            conv_kernel="direct", seed=0)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from gnv2.datasets.synth import generate

    return generate(tmp_path_factory.mktemp("synth") / "data", n=12, imgsz=64, seed=2, workers=1)


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory):
    model = gnv2.Model("yolov8n.yaml")
    run_dir = model.train(data=str(data), out=str(tmp_path_factory.mktemp("runs")), name="exp", **TINY)
    return model, run_dir


def test_train_returns_the_run_folder_and_the_model_stands_for_its_best_pt(trained):
    model, run_dir = trained
    assert isinstance(run_dir, Path) and (run_dir / "weights" / "best.pt").is_file()
    assert model.run_dir == run_dir and model.spec == str(run_dir / "weights" / "best.pt")


def test_val_returns_the_metrics_dict_gnv2_val_prints(trained, data):
    model, _ = trained
    metrics = model.val(str(data), batch=4, workers=0, progress=False)
    assert set(metrics) == {"mAP50", "mAP50-95", "P", "R", "per_class"}
    assert all(0.0 <= metrics[k] <= 1.0 for k in ("mAP50", "mAP50-95", "P", "R"))


def test_predict_on_files_gives_the_records_on_arrays_the_detections(trained, data, tmp_path):
    model, _ = trained
    images = sorted((Path(data).parent / "images" / "val").iterdir())[:2]
    records = model.predict(str(images[0].parent), out=str(tmp_path / "p"), conf=0.001, max_det=10, max_frames=2)
    assert [r["image"] for r in records] == [p.name for p in images]
    assert records[0] == json.loads((tmp_path / "p" / f"{images[0].stem}.json").read_text())
    frames = [cv2.imread(str(p)) for p in images]
    dets = model.predict(frames, conf=0.001, max_det=10)
    assert len(dets) == 2 and all(isinstance(d, Detections) for d in dets)
    np.testing.assert_allclose(dets[0].boxes, [d["box"] for d in records[0]["detections"]], atol=0.01)
    assert isinstance(model.predict(frames[0], conf=0.001, max_det=10)[0], Detections)


def test_export_returns_the_path_and_the_export_is_a_model_too(trained, data, tmp_path):
    model, _ = trained
    path = model.export(format="onnx", out=str(tmp_path / "best.onnx"), parity_images=1)  # parity-checked
    assert path == tmp_path / "best.onnx" and path.is_file()
    frame = cv2.imread(str(sorted((Path(data).parent / "images" / "val").iterdir())[0]))
    dets = gnv2.Model(path).predict(frame, conf=0.001, max_det=10)[0]
    assert isinstance(dets, Detections) and 0 < len(dets) <= 10
    assert dets.names == model.predict(frame, conf=0.001, max_det=10)[0].names == ["person", "cow"]


def test_import_gnv2_stays_light_and_model_is_public():
    code = "import sys, gnv2; assert 'torch' not in sys.modules; assert 'Model' in gnv2.__all__; print(gnv2.Model)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "gnv2.api.model.Model" in done.stdout, done.stderr
