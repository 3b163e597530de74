"""The run-folder habits YOLO users expect: patience (resume-safe), validation losses in results.csv, the
F1-confidence curve and the best-F1 confidence saved with the weights."""

import csv
import json
import math

import numpy as np
import pytest
import torch
import yaml

from gnv2.datasets import build_dataloader, load_data_config
from gnv2.eval.metrics import DetMetrics
from gnv2.models.io import load_weights, read_checkpoint
from gnv2.train import train
from gnv2.train.config import resolve_config
from gnv2.train.early_stop import EarlyStop
from gnv2.train.loss import build_loss
from gnv2.train.trainer import Trainer
from gnv2.train.val_loss import PredictWithMaps, batch_loss
from gnv2.eval.validate import evaluate
from gnv2.utils.defaults import load_defaults

from tiny_recipe import TINY

FAST = dict(TINY, batch=16, nbs=16)  # 32 train images: 2 steps an epoch
# Scripted validation fitness per epoch: best at 1, never beaten afterwards.
FITNESS = {1: 0.5, 2: 0.4, 3: 0.45, 4: 0.45, 5: 0.45}


class Killed(Exception):
    """Stands in for SIGKILL: raised inside validation, after the previous epoch's last.pt was written."""


def scripted_validate(kill_at=None):
    """Trainer.validate returning FITNESS[epoch] as mAP50 = mAP50-95 (so fitness is exactly that value)."""

    def validate(self, records=None):
        epoch = len(self.run.rows()) + 1  # rows are appended after validation
        if epoch == kill_at:
            raise Killed
        return DetMetrics(names=self.names, map50=FITNESS[epoch], map=FITNESS[epoch])

    return validate


def test_patience_stops_records_and_survives_a_kill(tiny_data, tmp_path, monkeypatch):
    """patience 2, best at epoch 1: the run must stop after epoch 3. Killed while validating epoch 2 and
    resumed, it still does: a resumed run that forgot the best epoch (0) would stop after epoch 2."""
    assert load_defaults()["patience"] == 100
    monkeypatch.setattr(Trainer, "validate", scripted_validate(kill_at=2))
    with pytest.raises(Killed):
        train("yolov8n", tiny_data, out=tmp_path, name="run", patience=2, **dict(FAST, epochs=5))
    ck = read_checkpoint(tmp_path / "run" / "weights" / "last.pt")
    assert ck["epoch"] == 1 and ck["early_stop"] == {"best_epoch": 1, "stopped_at": None}
    monkeypatch.setattr(Trainer, "validate", scripted_validate())
    run = train(resume=tmp_path / "run")
    with open(run / "results.csv") as f:
        assert [int(r["epoch"]) for r in csv.DictReader(f)] == [1, 2, 3]  # 2 epochs without a better fitness
    summary = json.loads((run / "metrics.json").read_text())
    args = yaml.safe_load((run / "args.yaml").read_text())
    assert summary["stopped_early"] == args["stopped_early"] == {"epoch": 3, "best_epoch": 1, "patience": 2}
    assert summary["epochs_done"] == 3 and summary["best_epoch"] == 1
    last, best = (read_checkpoint(run / "weights" / n) for n in ("last.pt", "best.pt"))
    assert last["finished"] and last["epoch"] == 3 and best["epoch"] == 1
    assert resolve_config(run / "args.yaml")["patience"] == 2  # args.yaml, record and all, is a valid --config


def test_patience_rule():
    stop = EarlyStop(2)
    assert [stop.step(e, best) for e, best in [(1, True), (2, False), (3, True), (4, False), (5, False)]] == \
        [False, False, False, False, True]
    assert stop.record() == {"epoch": 5, "best_epoch": 3, "patience": 2}
    off = EarlyStop(0)
    assert not any(off.step(e, e == 1) for e in range(1, 500)) and off.record() is None
    resumed = EarlyStop(2)
    resumed.load(EarlyStop(2).state() | {"best_epoch": 3})
    assert (resumed.step(4, False), resumed.step(5, False)) == (False, True)
    old_checkpoint = EarlyStop(2)  # resumed from a checkpoint without patience state, at epoch 120
    old_checkpoint.load(None, 120)
    assert (old_checkpoint.step(121, False), old_checkpoint.step(122, False)) == (False, True)


def independent_val_losses(weights, data, imgsz):
    """The training loss of ``weights`` on the val split, from the head's inputs (a forward hook), not the
    trainer's head switch: per-image mean of (box, cls, dfl)."""
    model, _ = load_weights(weights)
    cfg = dict(load_defaults(), **yaml.safe_load((weights.parents[1] / "args.yaml").read_text()))
    loss_fn = build_loss(model, cfg)
    names = load_data_config(data)["names"]
    loader = build_dataloader(load_data_config(data)["val"], names, imgsz, 2 * FAST["batch"], augment=False, hyp={},
                              workers=0, shuffle=False)  # the trainer's val batch: the loss normalises per batch
    seen = {}
    hook = model.head.register_forward_pre_hook(lambda m, inp: seen.update(x=inp[0]))
    total, n = torch.zeros(3), 0
    with torch.no_grad():
        for batch in loader:
            model(batch["images"].float() / 255.0)
            maps = model.head.forward_maps(seen["x"], model.head.cv2, model.head.cv3)
            total += loss_fn(maps, batch["targets"])[1] * len(batch["images"])
            n += len(batch["images"])
    hook.remove()
    return (total / n).numpy()


def test_val_losses_f1_curve_and_saved_conf(tiny_data, tmp_path, monkeypatch):
    seen = {}
    real_validate = Trainer.validate

    def recording_validate(self, records=None):
        metrics = real_validate(self, records)
        seen[len(self.run.rows()) + 1] = metrics
        return metrics

    monkeypatch.setattr(Trainer, "validate", recording_validate)
    run = train("yolov8n", tiny_data, out=tmp_path, name="habits", **dict(FAST, epochs=1, plots=True))
    with open(run / "results.csv") as f:
        rows = list(csv.DictReader(f))
    cols = [f"val/{n}_loss" for n in ("box", "cls", "dfl")]
    values = np.array([[float(r[c]) for c in cols] for r in rows])
    assert values.shape == (1, 3) and np.isfinite(values).all() and (values[:, 1] > 0).all()
    summary = json.loads((run / "metrics.json").read_text())
    best = read_checkpoint(run / "weights" / "best.pt")
    np.testing.assert_allclose(values[best["epoch"] - 1], independent_val_losses(run / "weights" / "best.pt",
                                                                                tiny_data, 64), rtol=0.02, atol=1e-3)
    assert (run / "F1_curve.png").read_bytes()[:4] == b"\x89PNG" and (run / "results.png").is_file()
    for epoch, metrics in seen.items():  # the losses beside the metrics, of that epoch's validation
        assert np.allclose(metrics.loss, values[epoch - 1], rtol=1e-5)
    # the best-F1 confidence of best.pt's epoch travels with best.pt, and metrics.json says it
    want = seen[best["epoch"]].deploy_conf
    assert "conf" in best and best["conf"] == want == summary["conf"]
    assert want is None or 0 < want < 1


def test_val_losses_leave_the_metrics_unchanged(tiny_data):
    """Scoring through PredictWithMaps gives the same metrics as the plain eval model, to the bit."""
    from gnv2.models import build_model

    data = load_data_config(tiny_data)
    model = build_model("yolov8n", nc=2, names=data["names"]).eval()
    loader = build_dataloader(data["val"], data["names"], 64, 8, augment=False, hyp={}, workers=0, shuffle=False)
    loss_fn = build_loss(model, load_defaults())
    kw = dict(conf=0.001, iou=0.7, max_det=300, progress=False)
    plain = evaluate(model, loader, data["names"], **kw)
    tapped = evaluate(PredictWithMaps(model), loader, data["names"], loss_fn=batch_loss(loss_fn), **kw)
    assert plain.loss is None and tapped.loss.shape == (3,) and all(math.isfinite(v) for v in tapped.loss)
    assert (plain.map, plain.map50, plain.precision, plain.recall) == (tapped.map, tapped.map50, tapped.precision,
                                                                        tapped.recall)
    assert np.array_equal(plain.f1_curve, tapped.f1_curve)
    assert not model.head.training and not any(m.training for m in model.modules())
