"""Training checkpoints: written atomically, read without unpickling code.

A checkpoint is the weights-file dict of ``gnv2.models.io`` (``format``, ``version``, ``model_cfg``,
``names``, ``model`` = EMA weights, which is what val/export use) plus the training state: the raw
model, optimizer, scheduler, EMA update count, epoch and iteration, best fitness, RNG states and the
resolved config. Only tensors and plain containers are stored, so ``torch.load(weights_only=True)``
reads it; a file that would need arbitrary unpickling is refused with a CheckpointError.
"""

import io
import random
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch

from gnv2.models.io import read_checkpoint, weights_dict
from gnv2.utils.fileio import atomic_open


def rng_state() -> dict:
    """Every RNG a training step draws from, as tensors and plain tuples (weights_only-safe)."""
    np_state = np.random.get_state()
    state = {
        "python": random.getstate(),
        "numpy": {
            "name": np_state[0],
            "keys": torch.from_numpy(np_state[1].astype(np.int64)),
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng_state(state: dict):
    random.setstate(_as_tuples(state["python"]))
    n = state["numpy"]
    keys = n["keys"].numpy().astype(np.uint32)
    np.random.set_state((n["name"], keys, n["pos"], n["has_gauss"], n["cached_gaussian"]))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _as_tuples(x):
    return tuple(_as_tuples(v) for v in x) if isinstance(x, (list, tuple)) else x


def plain(obj):
    """Config values as JSON-like plain data (Paths -> str), so the checkpoint stays weights_only-safe."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return str(obj)


def _state_dict(module):
    return {k: v.detach().cpu().clone() for k, v in module.state_dict().items()}


def build_checkpoint(ema_model, *, model=None, optimizer=None, scheduler=None, ema_updates=0, epoch=0,
                     iteration=0, best_fitness=0.0, config=None, metrics=None, half=False) -> dict:
    """The checkpoint dict; ``epoch`` is the number of finished epochs, ``iteration`` batches done in the next.

    Without ``model`` it is a plain weights file (what val/export need); with it, a resumable one.
    """
    ckpt = weights_dict(ema_model, half=half)
    ckpt.update(
        epoch=int(epoch),
        iteration=int(iteration),
        best_fitness=float(best_fitness),
        config=plain(config or {}),
        metrics=plain(metrics or {}),
        date=datetime.now(timezone.utc).isoformat(timespec="seconds"),
    )
    if model is not None:
        ckpt["train_model"] = _state_dict(model)
        ckpt["ema_updates"] = int(ema_updates)
        ckpt["optimizer"] = optimizer.state_dict() if optimizer is not None else None
        ckpt["scheduler"] = scheduler.state_dict() if scheduler is not None else None
        ckpt["rng"] = rng_state()
    return ckpt


def save_checkpoint(ckpt: dict, path) -> Path:
    """Write via a temp file in the same folder, fsync, rename: a crash never leaves a half file."""
    path = Path(path)
    buf = io.BytesIO()  # torch's zip writer turns a failed write into a RuntimeError: serialise first, then
    torch.save(ckpt, buf)  # the atomic writer, whose OSError (full disk, file-size limit) is one WriteError
    with atomic_open(path, "wb") as f:
        f.write(buf.getbuffer())
    return path


def is_resumable(ckpt: dict) -> bool:
    """Training state to continue from, and the run config that says what was trained on what."""
    config = ckpt.get("config")
    return (all(ckpt.get(k) is not None for k in ("train_model", "optimizer", "rng"))
            and isinstance(config, dict) and "model" in config and "data" in config)


def strip_checkpoint(path) -> Path:
    """Turn a finished run's checkpoint into a deployable weights file: EMA in fp16, no training state."""
    ckpt = read_checkpoint(path)
    for key in ("train_model", "optimizer", "scheduler", "rng", "ema_updates", "distill"):
        ckpt.pop(key, None)
    ckpt["model"] = {k: v.half() if v.dtype.is_floating_point else v for k, v in ckpt["model"].items()}
    ckpt["finished"] = True
    return save_checkpoint(ckpt, path)
