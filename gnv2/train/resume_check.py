"""The validator of a resume checkpoint (``last.pt``): every field ``--resume`` restores, checked first.

A last.pt is a gnv2 weights file (checked by ``gnv2.models.ckpt_checks``) plus training state that the
trainer hands to ``load_state_dict``, ``random.setstate`` and its counters. A file whose ``rng``,
``optimizer``, ``epoch``, ``partial`` or ``train_model`` is of another type or shape would fail deep
inside the loop, after the run folder was touched; here it is one CheckpointError line before that.
The optimizer and scheduler states are held to the ones a fresh build for the same model has: the same
keys, types and lengths, and per-parameter buffers of the parameter's shape.
"""

import math

import torch

from gnv2.models.ckpt_checks import check_state, is_int, is_number, kind
from gnv2.train.checkpoint import rng_state
from gnv2.train.freeze import freeze_layers, freeze_value
from gnv2.train.optim import build_optimizer, build_scheduler
from gnv2.utils.errors import CheckpointError, ConfigError

MAX_COUNT = 10**12  # iterations, optimizer steps, EMA updates
LOOSE = (type(None), bool, int, float)


class Wrong(Exception):
    """A field that is not what the trainer restores (the message says which and what)."""


def same_kind(saved, fresh, where):
    """``saved`` has the structure of ``fresh`` (a freshly built state): types, lengths, tensor shapes."""
    if saved is None or fresh is None:  # an optional value (foreach, a cached gaussian): None, a flag or a number
        if not (isinstance(saved, LOOSE) and isinstance(fresh, LOOSE)):
            raise Wrong(f"{where} is {kind(saved)}, expected {kind(fresh)}")
    elif isinstance(fresh, bool) or isinstance(fresh, str):
        if type(saved) is not type(fresh):
            raise Wrong(f"{where} is {kind(saved)}, expected {kind(fresh)}")
    elif is_number(fresh):
        if not is_number(saved) or not math.isfinite(saved):
            raise Wrong(f"{where} is {kind(saved)}, expected a finite number")
    elif isinstance(fresh, torch.Tensor):
        if not isinstance(saved, torch.Tensor) or saved.shape != fresh.shape or saved.dtype != fresh.dtype:
            raise Wrong(f"{where} is {_tensor(saved)}, expected {_tensor(fresh)}")
    elif isinstance(fresh, (list, tuple)):
        if not isinstance(saved, (list, tuple)) or len(saved) != len(fresh):
            raise Wrong(f"{where} is {kind(saved)}, expected {kind(fresh)}")
        for i, (s, f) in enumerate(zip(saved, fresh)):
            same_kind(s, f, f"{where}[{i}]")
    elif isinstance(fresh, dict):
        if not isinstance(saved, dict):
            raise Wrong(f"{where} is {kind(saved)}, expected a dict")
        for key, value in saved.items():
            if key not in fresh:
                raise Wrong(f"{where} has the unexpected key {key!r:.40}")
            same_kind(value, fresh[key], f"{where}.{key}")


def _tensor(value):
    return f"a {value.dtype} tensor of shape {tuple(value.shape)}" if isinstance(value, torch.Tensor) else kind(value)


def _check_rng(state):
    if not isinstance(state, dict):
        raise Wrong(f"rng is {kind(state)}, expected a dict of RNG states")
    fresh = rng_state()
    same_kind({k: v for k, v in state.items() if k != "cuda"}, fresh, "rng")
    if set(fresh) - {"cuda"} - set(state):
        raise Wrong(f"rng lacks {sorted(set(fresh) - {'cuda'} - set(state))}")
    version, words, _ = state["python"]
    if version != fresh["python"][0] or not all(is_int(w, 0, 2**32 - 1) for w in words) or not words[-1] <= 624:
        raise Wrong("rng.python is not a Mersenne Twister state (version 3, 625 words below 2**32)")
    numpy = state["numpy"]
    if numpy["name"] != "MT19937" or not is_int(numpy["pos"], 0, 624) or numpy["has_gauss"] not in (0, 1):
        raise Wrong("rng.numpy is not an MT19937 state (pos 0..624, has_gauss 0 or 1)")
    cuda = state.get("cuda")
    if cuda is not None and not (isinstance(cuda, (list, tuple)) and all(
            isinstance(t, torch.Tensor) and t.dtype == torch.uint8 and t.dim() == 1 for t in cuda)):
        raise Wrong(f"rng.cuda is {kind(cuda)}, expected a list of uint8 tensors")


def _check_optimizer(saved, optimizer):
    fresh = optimizer.state_dict()
    if not isinstance(saved, dict) or set(saved) != {"state", "param_groups"}:
        raise Wrong(f"optimizer is {kind(saved)}, expected an optimizer state dict (state, param_groups)")
    same_kind(saved["param_groups"], fresh["param_groups"], "optimizer.param_groups")
    ids = [i for group in saved["param_groups"] for i in group["params"]]
    if len(set(ids)) != len(ids) or not all(is_int(i, 0) for i in ids):
        raise Wrong("optimizer.param_groups params are not distinct parameter indices")
    shapes = {i: p.shape for i, p in zip(ids, (p for g in optimizer.param_groups for p in g["params"]))}
    if not isinstance(saved["state"], dict):
        raise Wrong(f"optimizer.state is {kind(saved['state'])}, expected a dict")
    for i, buffers in saved["state"].items():
        if i not in shapes or not isinstance(buffers, dict):
            raise Wrong(f"optimizer.state has an entry {kind(i)} that is no parameter's, or not a dict")
        for name, value in buffers.items():
            scalar = name == "step" and (is_number(value) or isinstance(value, torch.Tensor) and value.numel() == 1)
            if not scalar and not (isinstance(value, torch.Tensor) and value.is_floating_point()
                                   and value.shape == shapes[i]):
                raise Wrong(f"optimizer.state[{i}].{name!r:.30} is {_tensor(value)}, expected a float tensor of "
                            f"shape {tuple(shapes[i])}")


def _check_counters(ckpt, epochs):
    epoch = ckpt.get("epoch")
    if not is_int(epoch, 0, epochs):
        raise Wrong(f"epoch is {kind(epoch)}{f' {epoch}' if is_int(epoch) else ''}, expected finished epochs from 0 "
                    f"to the run's {epochs}")
    for field in ("iteration", "opt_steps", "ema_updates"):
        if ckpt.get(field) is not None and not is_int(ckpt[field], 0, MAX_COUNT):
            raise Wrong(f"{field} is {kind(ckpt[field])}, expected a count (int >= 0)")
    if ckpt.get("best_fitness") is not None and not (is_number(ckpt["best_fitness"])
                                                    and math.isfinite(ckpt["best_fitness"])):
        raise Wrong(f"best_fitness is {kind(ckpt['best_fitness'])}, expected a finite number")
    partial = ckpt.get("partial")
    if partial is not None:
        same_kind(partial, {"loss_sum": torch.zeros(3), "count": 0, "elapsed": 0.0}, "partial")
        if set(partial) != {"loss_sum", "count", "elapsed"} or not is_int(partial["count"], 0, MAX_COUNT) \
                or partial["elapsed"] < 0:
            raise Wrong("partial is not a running mean (loss_sum, count >= 0, elapsed >= 0)")
    stop = ckpt.get("early_stop")
    if stop is not None and not (isinstance(stop, dict) and is_int(stop.get("best_epoch"), -1, epochs)
                                 and (stop.get("stopped_at") is None or is_int(stop["stopped_at"], 0, epochs))):
        raise Wrong(f"early_stop is {kind(stop)}, expected best_epoch and stopped_at epochs of the run")


def check_resume_state(ckpt, path, model):
    """Every field ``--resume`` restores from ``ckpt`` (already a checked gnv2 weights file whose 'model' fits
    ``model``, built from its config): config, counters, train_model, optimizer, scheduler, rng. The rows the
    run froze are frozen in ``model`` first: its optimizer holds only the others."""
    config = ckpt["config"]
    try:
        if not (isinstance(config.get("model"), str) and isinstance(config.get("data"), str)
                and is_int(config.get("epochs"), 1, MAX_COUNT)):
            raise Wrong("config lacks the run's model and data (str) or epochs (int >= 1)")
        _check_counters(ckpt, config["epochs"])
        check_state(ckpt["train_model"], model.state_dict(), path, "train_model")
        same_kind(ckpt["train_model"], model.state_dict(), "train_model")
        freeze_layers(model, freeze_value(config.get("freeze"), "freeze"))
        optimizer = build_optimizer(model, config.get("optimizer", "SGD"), 0.01, 0.9, 0.0)
        scheduler = build_scheduler(optimizer, config["epochs"], 0.01)  # adds initial_lr to the groups
        _check_optimizer(ckpt["optimizer"], optimizer)
        if ckpt.get("scheduler") is not None:
            same_kind(ckpt["scheduler"], scheduler.state_dict(), "scheduler")
        _check_rng(ckpt["rng"])
    except Wrong as e:
        raise CheckpointError(f"{path}: cannot resume: {e}") from None
    except ConfigError as e:  # the saved optimizer name is none gnv2 builds
        raise CheckpointError(f"{path}: cannot resume: its config: {e}") from None
