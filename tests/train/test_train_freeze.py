"""`train --freeze N` / `freeze: [rows]`: the rows named keep their starting weights through training (no
gradient, not in the optimizer), the others learn, and the value survives a resume; bad values are one line."""

import pytest
import torch
import yaml
from tiny_recipe import TINY

from gnv2.eval.metrics import DetMetrics
from gnv2.models.io import read_checkpoint
from gnv2.train import train
from gnv2.train.config import resolve_config
from gnv2.train.ema import unwrap
from gnv2.train.freeze import describe_freeze
from gnv2.train.trainer import Trainer
from gnv2.utils.errors import ConfigError


def rows_of(state, rows):
    return {k: v for k, v in state.items() if int(k.split(".")[1]) in rows}


def weights_only(state):
    """Parameters, not BatchNorm statistics (those follow the new images in frozen rows too)."""
    return {k: v for k, v in state.items() if not k.endswith(("running_mean", "running_var", "num_batches_tracked"))}


@pytest.mark.parametrize("given, rows", [(3, [0, 1, 2]), ("[0, 4]", [0, 4])])
def test_frozen_rows_keep_their_weights_and_the_rest_learn(tiny_data, tmp_path, capsys, monkeypatch, given, rows):
    seen, before_train = {}, Trainer.before_train

    def set_up(self):  # the trainer as training starts: its model's weights and its optimizer
        before_train(self)
        seen["trainer"], model = self, unwrap(self.model)
        seen["start"] = {k: v.clone() for k, v in weights_only(model.state_dict()).items()}
        seen["optimized"] = {id(p) for g in self.optimizer.param_groups for p in g["params"]}

    monkeypatch.setattr(Trainer, "before_train", set_up)
    run = train("yolov8n", tiny_data, out=tmp_path, name="run", freeze=given, **dict(TINY, epochs=2))
    model, start = unwrap(seen["trainer"].model), seen["start"]
    for i, layer in enumerate(model.layers):  # frozen rows: no gradient, not in the optimizer
        assert all((id(p) in seen["optimized"]) == (i not in rows and p.requires_grad) for p in layer.parameters())
        assert i in rows or i == len(model.layers) - 1 or all(p.requires_grad for p in layer.parameters())
    frozen = sum(p.numel() for r in rows for p in model.layers[r].parameters())
    assert describe_freeze(rows, frozen) in capsys.readouterr().out
    end = weights_only(model.state_dict())
    assert all(torch.equal(end[k], v) for k, v in rows_of(start, rows).items())  # bit for bit
    others = [k for k in start if k not in rows_of(start, rows)]
    learnt = [k for k in others if not torch.equal(end[k], start[k])]
    assert len(learnt) >= len(others) - 1  # every other tensor but the fixed DFL conv
    recorded = rows if isinstance(given, str) else given
    assert read_checkpoint(run / "weights" / "last.pt")["config"]["freeze"] == recorded
    assert yaml.safe_load((run / "args.yaml").read_text())["freeze"] == recorded


class Killed(Exception):
    """Stands in for SIGKILL, raised while validating epoch 2 (after epoch 1's last.pt was written)."""


def test_a_resumed_run_keeps_its_frozen_rows(tiny_data, tmp_path, monkeypatch):
    seen = []

    def validate(self, records=None):  # scripted: the run's state at each epoch's end, then a fixed fitness
        model = unwrap(self.model)
        seen.append([all(not p.requires_grad for p in layer.parameters()) for layer in model.layers[:4]])
        if len(self.run.rows()) == 1 and len(seen) == 2:
            raise Killed
        return DetMetrics(names=self.names, map50=0.5, map=0.5)

    monkeypatch.setattr(Trainer, "validate", validate)
    with pytest.raises(Killed):
        train("yolov8n", tiny_data, out=tmp_path, name="run", freeze=2, **dict(TINY, epochs=3))
    at_kill = read_checkpoint(tmp_path / "run" / "weights" / "last.pt")["train_model"]
    run = train(resume=tmp_path / "run")
    assert seen == [[True, True, False, False]] * 4  # epoch 1, the killed epoch 2, then epochs 2 and 3 resumed
    final = read_checkpoint(run / "weights" / "last.pt")["model"]  # stripped: the EMA weights, in FP16

    def same(k):  # equal to FP16 rounding (and the EMA's own of a constant)
        return torch.allclose(final[k].float(), at_kill[k].float(), rtol=2e-3, atol=1e-5)

    weights = [k for k in weights_only(at_kill) if k.startswith(("layers.0.", "layers.1.", "layers.2."))]
    assert all(same(k) for k in weights if not k.startswith("layers.2."))
    assert not same("layers.2.cv1.conv.weight")  # row 2 learnt on after the resume


@pytest.mark.parametrize("value, message", [
    (-1, "--freeze: -1 is not a layer count or a row index"),
    (True, "--freeze: True is not a layer count"),
    ("1.5", "--freeze: '1.5' is not a layer count"),
    ([], "--freeze: an empty list freezes nothing"),
])
def test_bad_freeze_values_are_one_line(value, message):
    with pytest.raises(ConfigError, match=message):
        resolve_config(freeze=value)


@pytest.mark.parametrize("value, message", [
    (23, r"freeze: rows 0-22 are every layer of yolov8n; nothing would train"),
    (30, r"freeze 30: yolov8n has 23 layers \(rows 0-22\); freezing them all would leave nothing to train"),
    ([1, 30], r"freeze: row 30 is not a layer of yolov8n \(rows 0-22\)"),
])
def test_freezing_past_the_model_is_refused_before_a_run_folder(tiny_data, tmp_path, value, message):
    with pytest.raises(ConfigError, match=message):
        train("yolov8n", tiny_data, out=tmp_path, name="run", freeze=value, **TINY)
    assert not (tmp_path / "run").exists()
