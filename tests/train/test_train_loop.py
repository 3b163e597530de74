"""The loop's mechanics on tiny data: same seed -> same losses, the run folder, clear stop on NaN."""

import csv
import json

import pytest
import yaml

from gnv2.models.io import load_weights, read_checkpoint
from gnv2.train import train
from gnv2.train import trainer as trainer_module
from gnv2.train.records import next_run_dir
from gnv2.train.trainer import NonFiniteLossError
from gnv2.utils.errors import ConfigError

from tiny_recipe import TINY


def losses(run_dir):
    with open(run_dir / "results.csv") as f:
        rows = list(csv.DictReader(f))
    return [[float(r[k]) for k in ("train/box_loss", "train/cls_loss", "train/dfl_loss")] for r in rows]


def test_same_seed_same_first_epoch_losses_and_run_folder(tiny_data, tmp_path):
    a = train("yolov8n", tiny_data, out=tmp_path, name="a", seed=3, **TINY)
    b = train("yolov8n", tiny_data, out=tmp_path, name="b", seed=3, **TINY)
    c = train("yolov8n", tiny_data, out=tmp_path, name="c", seed=4, **TINY)
    assert losses(a) == losses(b)
    assert losses(a) != losses(c)
    assert len(losses(a)) == 1 and all(v > 0 for v in losses(a)[0])
    args = yaml.safe_load((a / "args.yaml").read_text())
    assert args["seed"] == 3 and args["imgsz"] == 64 and args["model"] == "yolov8n"
    # optimizer auto resolved for this 1-epoch run from scratch (lr0 fitted to 2 classes; TINY's own nbs kept)
    assert (args["optimizer"], args["lr0"], args["momentum"], args["nbs"]) == ("AdamW", 0.001667, 0.9, 4)
    assert args["backbone_lr"] == 5.0  # from scratch (a yolov8n has no whole-backbone row for it to act on)
    for name in ("last.pt", "best.pt"):
        ck = read_checkpoint(a / "weights" / name)
        assert ck["finished"] and ck["epoch"] == 1 and "optimizer" not in ck
        model, _ = load_weights(a / "weights" / name)
        assert model.names == ["person", "cow"]
    summary = json.loads((a / "metrics.json").read_text())  # what the grid reads: best, final, curve
    with open(a / "results.csv") as f:
        (row,) = list(csv.DictReader(f))
    assert summary["best_epoch"] == summary["epochs_done"] == summary["final"]["epoch"] == 1
    assert summary["curve"] == [float(row["metrics/mAP50(B)"])] and summary["final"]["fitness"] == float(row["fitness"])


def test_run_folders_increment(tmp_path):
    (tmp_path / "exp").mkdir()
    (tmp_path / "exp2").mkdir()
    assert next_run_dir(tmp_path, "exp").name == "exp3"
    assert next_run_dir(tmp_path, "exp", exist_ok=True).name == "exp"


def test_non_finite_loss_names_the_batch_files(tiny_data, tmp_path, monkeypatch):
    real_build = trainer_module.build_loss

    def poisoned(model, hyp):
        loss_fn = real_build(model, hyp)
        calls = {"n": 0}

        def forward(preds, targets):
            calls["n"] += 1
            total, parts = loss_fn(preds, targets)
            if calls["n"] == 2:
                parts = parts.clone()
                parts[1] = float("nan")
                total = total * float("nan")
            return total, parts

        forward.to = lambda device: forward
        return forward

    monkeypatch.setattr(trainer_module, "build_loss", poisoned)
    with pytest.raises(NonFiniteLossError, match=r"batch 1 .*cls=nan.*\.jpg"):
        train("yolov8n", tiny_data, out=tmp_path, name="nan", **TINY)


def test_bad_hyper_parameters_are_config_errors(tiny_data, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("lr0: 0.02\nmomentun: 0.9\n")
    with pytest.raises(ConfigError, match=r"bad.yaml:2: unknown hyper-parameter 'momentun'"):
        train("yolov8n", tiny_data, config=bad, out=tmp_path)
    with pytest.raises(ConfigError, match="imgsz must be a multiple of 32"):
        train("yolov8n", tiny_data, imgsz=100, out=tmp_path)
    with pytest.raises(ConfigError, match="--epochs two: expected a whole number from 1 to 1000000"):
        train("yolov8n", tiny_data, epochs="two", out=tmp_path)


