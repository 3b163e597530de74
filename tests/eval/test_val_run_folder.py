"""`gnv2 val` writes its own run folder, as the reference's does: runs/val/exp, exp2, ... (project / name /
exist_ok by train's one rule), or exactly --out; with metrics.json and the figures. Python callers of
validate_weights (the grid, scripts) write nothing unless they ask."""

import json

import cv2
import pytest

from gnv2.cli import main
from gnv2.datasets.synth import generate
from gnv2.eval.validate import validate_weights
from gnv2.models.io import save_weights
from gnv2.models.zoo import build_model

FIGURES = ["P_curve.png", "R_curve.png", "F1_curve.png", "PR_curve.png", "confusion_matrix.png",
           "confusion_matrix_normalized.png", "val_batch0_labels.jpg", "val_batch0_pred.jpg"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Random-weights yolov8n of the synth classes (val needs no trained model) and a 6-image set."""
    root = tmp_path_factory.mktemp("val_runs")
    data = generate(root / "data", n=6, imgsz=64, seed=0)
    weights = save_weights(build_model("yolov8n", names=["person", "cow"]), root / "w.pt")
    return weights, data


def val(files, *extra):
    weights, data = files
    return main(["val", "--weights", str(weights), "--data", str(data), "--imgsz", "64", "--workers", "0", *extra])


def test_each_cli_run_gets_a_new_folder_with_metrics_and_figures(files, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert val(files, "--json") == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert val(files) == 0
    assert "results saved to runs/val/exp2" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "runs" / "val").iterdir()) == ["exp", "exp2"]
    for run in ("exp", "exp2"):
        folder = tmp_path / "runs" / "val" / run
        assert sorted(p.name for p in folder.iterdir()) == sorted(FIGURES + ["metrics.json"])
        for name in FIGURES:
            image = cv2.imread(str(folder / name))
            assert image is not None and min(image.shape[:2]) >= 300, name
        saved = json.loads((folder / "metrics.json").read_text())
        assert {k: saved[k] for k in printed} == printed  # the numbers the command printed
        assert (saved["split"], saved["imgsz"], saved["n_images"], saved["conf"]) == ("val", 64, 1, 0.001)


def test_project_name_exist_ok_and_out(files, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert val(files, "project=p", "name=mine", "plots=false") == 0
    assert val(files, "--project", "p", "--name", "mine", "--no-plots") == 0
    assert val(files, "--project", "p", "--name", "mine", "--exist-ok", "--no-plots") == 0
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["mine", "mine2"]
    assert [p.name for p in (tmp_path / "p" / "mine").iterdir()] == ["metrics.json"]
    assert val(files, "--out", "exact", "--save-json", "--no-plots") == 0  # --out: this very folder, as before
    assert sorted(p.name for p in (tmp_path / "exact").iterdir()) == ["ground_truth.json", "metrics.json",
                                                                      "predictions.json"]
    assert not (tmp_path / "runs").exists()


def test_python_callers_and_failed_runs_write_nothing(files, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    weights, data = files
    metrics = validate_weights(weights, data, imgsz=64, workers=0, progress=False)
    assert metrics.n_images == 1 and list(tmp_path.iterdir()) == []
    assert main(["val", "--weights", str(tmp_path / "missing.pt"), "--data", str(data)]) == 2
    assert main(["val", "--weights", str(weights), "--data", str(tmp_path / "none.yaml")]) == 2
    assert list(tmp_path.iterdir()) == []
