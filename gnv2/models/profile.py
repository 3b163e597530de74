"""Complexity figures as the field reports them: parameter count, GFLOPs and FP16 weights size."""

import copy
import os
import tempfile

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from gnv2.models.io import save_weights
from gnv2.models.zoo import build_model

# What the published YOLO figures count (their counter, thop, hooks nn.Module kinds): the FLOPs torch's
# FlopCounterMode attributes to convolution and linear layers, plus the per-element work of normalisation
# and average pooling. Functional products inside custom modules (attention's q @ k) are left out, as
# thop leaves them out, so every zoo figure equals thop's (checked for all of them at 640) and the
# paper's deltas stay comparable. Copies and compares (nearest upsampling, max-pooling, activations,
# concatenation) count zero.
PAPER_IMGSZ = 640  # the size the paper (and YOLOv8's tables) report GFLOPs at
COUNTED_LAYERS = (nn.Conv1d, nn.Conv2d, nn.Conv3d, nn.ConvTranspose1d, nn.ConvTranspose2d, nn.ConvTranspose3d,
                  nn.Linear)
PER_ELEMENT_LAYERS = (nn.modules.batchnorm._BatchNorm, nn.LayerNorm, nn.modules.instancenorm._InstanceNorm,
                      nn.modules.pooling._AdaptiveAvgPoolNd, nn.modules.pooling._AvgPoolNd)


def count_params(model):
    return sum(p.numel() for p in model.parameters())


def _per_element_macs(module, inputs, output):
    """Multiply-accumulates of a normalisation or average-pooling layer, by thop's rules."""
    if isinstance(module, (nn.modules.batchnorm._BatchNorm, nn.LayerNorm, nn.modules.instancenorm._InstanceNorm)):
        affine = getattr(module, "affine", False) or getattr(module, "elementwise_affine", False)
        return 2 * inputs[0].numel() * (2 if affine else 1)  # normalise (2) and scale-shift (x2)
    if isinstance(module, nn.modules.pooling._AdaptiveAvgPoolNd):
        window = inputs[0].shape[2:].numel() / output.shape[2:].numel()
        return int((window + 1) * output.numel())  # the window's sum and one division per output
    if isinstance(module, nn.modules.pooling._AvgPoolNd):
        return output.numel()
    return 0



def count_gflops(model, imgsz=None):
    """GFLOPs = 2 x multiply-accumulates of one zero 1x3xSxS image, eval mode, unfused (YOLOv8's convention);
    ``imgsz`` None: the paper's reporting size, ``PAPER_IMGSZ``."""
    imgsz = PAPER_IMGSZ if imgsz is None else imgsz
    m = copy.deepcopy(model).eval()
    macs = []
    hooks = [mod.register_forward_hook(lambda mod, i, o: macs.append(_per_element_macs(mod, i, o)))
             for mod in m.modules() if isinstance(mod, PER_ELEMENT_LAYERS)]
    counter = FlopCounterMode(display=False, depth=None)
    try:
        with torch.no_grad(), counter:
            m(torch.zeros(1, 3, imgsz, imgsz))
    finally:
        for h in hooks:
            h.remove()
    counts = counter.get_flop_counts()
    root = type(m).__name__
    layers = {f"{root}.{name}" for name, mod in m.named_modules() if isinstance(mod, COUNTED_LAYERS)}
    if layers and not layers & set(counts):
        raise RuntimeError("FlopCounterMode names modules differently in this torch; update count_gflops")
    products = sum(sum(ops.values()) for key, ops in counts.items() if key in layers)
    return (products + 2 * sum(macs)) / 1e9


def fp16_size_mb(model):
    """Bytes of the FP16 weights file gnv2 writes for this model, / 1e6."""
    fd, tmp = tempfile.mkstemp(suffix=".pt")
    os.close(fd)
    try:
        save_weights(model, tmp, half=True)
        return os.path.getsize(tmp) / 1e6
    finally:
        os.unlink(tmp)


def profile_model(name, nc=2, imgsz=None, model=None):
    """dict(model, nc, imgsz, params, gflops, size_mb, layers) for a zoo name or YAML path (imgsz None: the
    paper's ``PAPER_IMGSZ``)."""
    imgsz = PAPER_IMGSZ if imgsz is None else imgsz
    model = model if model is not None else build_model(name, nc=nc)
    return {
        "model": str(name),
        "nc": model.nc,
        "imgsz": imgsz,
        "params": count_params(model),
        "gflops": round(count_gflops(model, imgsz), 4),
        "size_mb": round(fp16_size_mb(model), 3),
        "layers": len(list(model.modules())),
    }
