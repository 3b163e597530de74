"""Optimizer, learning-rate schedule and warm-up of the YOLOv8 recipe.

Parameter groups:
  0. biases                       no weight decay, warm-up lr starts at ``warmup_bias_lr``
  1. conv / linear weights        weight decay
  2. norm weights and the rest    no weight decay (decaying BN scales only shrinks activations)
  3+ the same three for each module given an lr gain (YOLOv10's one-to-one class branch, ``o2o_cls_lr``)
"""

import math

import numpy as np
import torch
import torch.nn as nn

from gnv2.models.registry import WholeBackbone
from gnv2.utils.errors import ConfigError

_DECAYED = (nn.modules.conv._ConvNd, nn.Linear)


def param_groups(model: nn.Module):
    """Split trainable parameters into (biases, decayed conv/linear weights, other weights)."""
    biases, decayed, other = [], [], []
    seen = set()
    for module in model.modules():
        for name, p in module.named_parameters(recurse=False):
            if not p.requires_grad or id(p) in seen:
                continue
            seen.add(id(p))
            if name == "bias":
                biases.append(p)
            elif isinstance(module, _DECAYED) and name == "weight":
                decayed.append(p)
            else:
                other.append(p)
    return biases, decayed, other


def _make(cls, groups, **kw):
    """A fused optimizer (one kernel over all parameters; ~3x faster than foreach on CPU) where this torch
    build has one for the device, else the multi-tensor (foreach) one; never the per-parameter loop."""
    try:
        return cls(groups, fused=True, **kw)
    except (RuntimeError, TypeError, ValueError):
        return cls(groups, foreach=True, **kw)


def build_optimizer(model: nn.Module, name="SGD", lr=0.01, momentum=0.937, weight_decay=5e-4, lr_gains=()):
    """SGD with Nesterov momentum or AdamW (beta1 = momentum) over the three parameter groups; each
    (module, gain) of ``lr_gains`` gets its own three at ``lr * gain`` (schedule and warm-up scale with it)."""
    gained = [(param_groups(module), gain) for module, gain in lr_gains]
    taken = {id(p) for parts, _ in gained for part in parts for p in part}
    own = [[p for p in part if id(p) not in taken] for part in param_groups(model)]
    groups = []
    for (biases, decayed, other), gain in [(own, 1.0), *gained]:  # the model's own three stay groups 0-2 (pg0-pg2)
        groups += [{"params": biases, "weight_decay": 0.0, "warmup_bias": True, "lr": lr * gain},
                   {"params": decayed, "weight_decay": weight_decay, "lr": lr * gain},
                   {"params": other, "weight_decay": 0.0, "lr": lr * gain}]
    key = str(name).lower()
    if key == "sgd":
        return _make(torch.optim.SGD, groups, lr=lr, momentum=momentum, nesterov=True)
    if key == "adamw":
        return _make(torch.optim.AdamW, groups, lr=lr, betas=(momentum, 0.999))
    raise ConfigError(f"optimizer: {name!r} is not supported; use SGD or AdamW")


def lr_lambda(epochs: int, lrf: float, cosine: bool = False):
    """Multiplier of lr0 at an epoch: linear or cosine from 1 down to ``lrf`` at the last epoch."""
    epochs = max(int(epochs), 1)
    if cosine:
        return lambda e: ((1 - math.cos(e * math.pi / epochs)) / 2) * (lrf - 1) + 1
    return lambda e: max(1 - e / epochs, 0) * (1.0 - lrf) + lrf


def build_scheduler(optimizer, epochs: int, lrf: float, cosine: bool = False):
    return torch.optim.lr_scheduler.LambdaLR(optimizer, lr_lambda=lr_lambda(epochs, lrf, cosine))


def warmup_iters(warmup_epochs: float, batches_per_epoch: int, min_iters: int, epochs: int) -> int:
    """Warm-up length in iterations: ``warmup_epochs`` of batches, at least ``min_iters``, but never into the
    final epoch (a short run would otherwise spend most of its budget warming up); -1 for none."""
    n = min(max(round(warmup_epochs * batches_per_epoch), int(min_iters)), max(int(epochs) - 1, 0) * batches_per_epoch)
    return n if warmup_epochs > 0 and n > 0 else -1


def nominal_steps(n_images: int, batch: int, nbs: int, epochs: int) -> int:
    """Optimizer steps the run would take at the nominal batch: how long a run is, whatever its batch."""
    return math.ceil(n_images / max(int(batch), int(nbs))) * int(epochs)


SCRATCH_BACKBONE_LR = 5.0  # a short run from scratch: lr gain of a whole-backbone row (README, optimizer auto)


def auto_recipe(cfg: dict, explicit, n_images: int, nc: int, scratch: bool = False):
    """What ``optimizer: auto`` sets, as ({key: value}, one-line reason); ({}, None) for a named optimizer.

    A long run (at least ``short_run_steps`` nominal steps) keeps the YOLOv8 SGD recipe. A short one --
    fine-tuning a barn set, a grid row, a test -- has too few steps for SGD's lr0 0.01 to settle and for
    accumulation to ``nbs`` to pay: it takes AdamW at lr0 0.002 * 5 / (4 + nc), beta1 0.9, no raised bias
    lr in warm-up, and a step every batch (nbs = batch); from ``scratch`` (no weights to start from) an
    ImageNet-style backbone row learns at ``SCRATCH_BACKBONE_LR`` x lr0 (``backbone_lr``, see
    ``backbone_gains``); mosaic stays on for at least the first half of
    the epochs, and YOLOv10's one-to-one assigner anneals its top-k over the first quarter (``o2o_anneal`` 0.25),
    its class branch learns at 5x the lr (``o2o_cls_lr``) and its gradients reach the neck (``o2o_detach`` off).
    Keys the user set (``explicit``) are kept.
    """
    if str(cfg["optimizer"]).lower() != "auto":
        return {}, None
    steps = nominal_steps(n_images, cfg["batch"], cfg["nbs"], cfg["epochs"])
    if steps >= cfg["short_run_steps"]:
        return {"optimizer": "SGD"}, f"{steps} nominal steps >= short_run_steps {cfg['short_run_steps']}: SGD"
    short = {"lr0": round(0.002 * 5 / (4 + nc), 6), "momentum": 0.9, "warmup_bias_lr": 0.0, "nbs": int(cfg["batch"]),
             "close_mosaic": min(int(cfg["close_mosaic"]), int(cfg["epochs"]) // 2), "o2o_anneal": 0.25,
             "o2o_cls_lr": 5.0, "o2o_detach": False}
    if scratch:
        short["backbone_lr"] = SCRATCH_BACKBONE_LR
    chosen = dict({k: v for k, v in short.items() if k not in explicit}, optimizer="AdamW")
    settings = ", ".join(f"{k} {v}" for k, v in chosen.items() if k != "optimizer")
    start = "from scratch" if scratch else "from weights"
    return chosen, (f"{steps} nominal steps < short_run_steps {cfg['short_run_steps']}, {start}: "
                    f"AdamW ({settings or 'as set'})")


def apply_one2one_settings(model: nn.Module, cfg: dict):
    """Set YOLOv10's one-to-one branch as the config says: its neck input detached or not (``o2o_detach``, set on
    the head), and the (module, gain) list for ``build_optimizer`` (``o2o_cls_lr``); ``[]`` for other heads.

    With AdamW a loss weight barely changes the steps of a branch only its own loss reaches; its lr does. The
    one-to-one class branch is where duplicate suppression is learned, and on a short run it is the slowest
    part to learn it (README, YOLOv10 on short runs)."""
    head = model.head
    if not hasattr(head, "one2one_cv3"):
        return []
    head.detach_one2one = bool(cfg["o2o_detach"])
    gain = float(cfg["o2o_cls_lr"])  # > 0, checked with the config (gnv2.train.config)
    return [] if gain == 1.0 else [(head.one2one_cv3, gain)]


def backbone_gains(model: nn.Module, cfg: dict):
    """(row, ``backbone_lr``) for each whole-backbone row of ``model``; ``[]`` at gain 1 (optimizer auto sets it
    for short runs from scratch only).

    GhostNetV2, EfficientNet, VanillaNet and timm rows are ImageNet feature extractors built of convs with
    few inputs per output (depthwise, narrow 1x1): their weights start large (init scale 1 / sqrt(fan-in)),
    and AdamW moves every weight by about lr per step whatever its scale, so at YOLO's lr0 they learn far
    slower than the CSP rows around them. A timm row built ``pretrained`` is left at lr0."""
    gain = float(cfg["backbone_lr"])  # > 0, checked with the config (gnv2.train.config)
    if gain == 1.0:
        return []
    rows = [row for row in model.layers if isinstance(row, WholeBackbone) and not getattr(row, "pretrained", False)]
    return [(row, gain) for row in rows]


def accumulation_steps(batch: int, nbs: int) -> int:
    """Batches per optimizer step so that one step sees about ``nbs`` images."""
    return max(round(nbs / batch), 1)


def scaled_weight_decay(weight_decay: float, batch: int, nbs: int) -> float:
    """Weight decay per step, scaled by how many images one optimizer step actually sees."""
    return weight_decay * batch * accumulation_steps(batch, nbs) / nbs


def apply_warmup(optimizer, it: int, n_warmup: int, epoch: int, lf, hyp: dict, batch: int) -> int:
    """Ramp lr (biases down from ``warmup_bias_lr``, others up from 0) and momentum; returns accumulate.

    Call once per iteration while ``it <= n_warmup``; accumulation also ramps from 1 to nbs/batch so
    the first steps are taken often.
    """
    xp = [0, n_warmup]
    accumulate = max(1, int(np.interp(it, xp, [1, hyp["nbs"] / batch]).round()))
    for j, group in enumerate(optimizer.param_groups):
        start = hyp["warmup_bias_lr"] if group.get("warmup_bias", j == 0) else 0.0  # j == 0: an older checkpoint
        group["lr"] = float(np.interp(it, xp, [start, group["initial_lr"] * lf(epoch)]))
        if "momentum" in group:
            group["momentum"] = float(np.interp(it, xp, [hyp["warmup_momentum"], hyp["momentum"]]))
        elif "betas" in group:
            beta1 = float(np.interp(it, xp, [hyp["warmup_momentum"], hyp["momentum"]]))
            group["betas"] = (beta1, group["betas"][1])
    return accumulate
