"""Checkpoints: round trip with RNG streams, atomic replacement, and refusal of code-running pickles."""

import os
import pickle
import random

import numpy as np
import pytest
import torch

from gnv2.models import build_model
from gnv2.eval.metrics import fitness
from gnv2.models.io import load_weights, read_checkpoint
from gnv2.train.checkpoint import build_checkpoint, restore_rng_state, save_checkpoint, strip_checkpoint
from gnv2.train.ema import ModelEMA
from gnv2.train.optim import build_optimizer, build_scheduler
from gnv2.utils.errors import CheckpointError


@pytest.fixture(scope="module")
def state():
    torch.manual_seed(0)
    model = build_model("yolov8n", nc=2, names=["person", "cow"])
    ema = ModelEMA(model)
    opt = build_optimizer(model)
    sched = build_scheduler(opt, 10, 0.01)
    model(torch.rand(1, 3, 64, 64))[0].sum().backward()
    opt.step()
    ema.update(model)
    return model, ema, opt, sched


def test_round_trip_restores_everything(tmp_path, state):
    model, ema, opt, sched = state
    ck = build_checkpoint(ema.ema, model=model, optimizer=opt, scheduler=sched, ema_updates=ema.updates, epoch=3,
                          iteration=7, best_fitness=0.25, config={"lr0": 0.01, "out": tmp_path})
    path = save_checkpoint(ck, tmp_path / "last.pt")
    expected = (random.random(), float(np.random.rand()), float(torch.rand(1)))
    loaded = read_checkpoint(path)
    assert loaded["epoch"] == 3 and loaded["iteration"] == 7 and loaded["config"]["out"] == str(tmp_path)
    assert loaded["optimizer"]["param_groups"][1]["weight_decay"] == opt.param_groups[1]["weight_decay"]
    for k, v in model.state_dict().items():
        assert torch.equal(loaded["train_model"][k], v)
    restore_rng_state(loaded["rng"])
    assert (random.random(), float(np.random.rand()), float(torch.rand(1))) == expected
    weights_model, _ = load_weights(path)  # the EMA is what val/export read
    for k, v in ema.ema.state_dict().items():
        assert torch.equal(weights_model.state_dict()[k], v)
    assert fitness(type("M", (), {"map50": 0.5, "map": 0.3})()) == pytest.approx(0.05 + 0.27)


def test_strip_leaves_half_precision_weights(tmp_path, state):
    model, ema, opt, sched = state
    path = save_checkpoint(build_checkpoint(ema.ema, model=model, optimizer=opt, scheduler=sched), tmp_path / "b.pt")
    full = path.stat().st_size
    strip_checkpoint(path)
    ck = read_checkpoint(path)
    assert ck["finished"] and "optimizer" not in ck and ck["model"]["layers.0.conv.weight"].dtype == torch.float16
    assert path.stat().st_size < full / 4


def test_failed_write_keeps_previous_file(tmp_path, state, monkeypatch):
    model, ema, *_ = state
    path = save_checkpoint(build_checkpoint(ema.ema, epoch=1), tmp_path / "last.pt")
    good = path.read_bytes()

    def crash(obj, f, *a, **k):
        f.write(b"half a checkpoint")
        raise KeyboardInterrupt  # e.g. Ctrl-C in the middle of the write

    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(build_checkpoint(ema.ema, epoch=2), path)
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]  # no temp file left behind


class _RunsCode:
    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_code_running_pickle_is_refused(tmp_path):
    marker = tmp_path / "pwned"
    payload = _RunsCode()
    payload.marker = marker
    evil = tmp_path / "evil.pt"
    torch.save({"format": "gnv2", "model": {}, "x": payload}, evil)
    with pytest.raises(CheckpointError, match="evil.pt"):
        read_checkpoint(evil)
    assert not marker.exists()
    raw = tmp_path / "raw.pt"
    raw.write_bytes(pickle.dumps(payload))
    with pytest.raises(CheckpointError):
        read_checkpoint(raw)
    assert not marker.exists()


def test_truncated_and_foreign_files_are_refused(tmp_path, state):
    model, ema, *_ = state
    path = save_checkpoint(build_checkpoint(ema.ema), tmp_path / "w.pt")
    cut = tmp_path / "cut.pt"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="cut.pt"):
        read_checkpoint(cut)
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(CheckpointError, match="not a gnv2"):
        read_checkpoint(foreign)
