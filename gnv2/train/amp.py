"""Which precision a training step runs in, and the autocast that gives it.

``amp: true`` means FP16 autocast with a GradScaler on CUDA (as before) and BF16 autocast on a CPU that
computes BF16 in hardware (``amx_bf16`` or ``avx512_bf16`` among its flags: a CPU fact, never a timing, so
one command takes one precision on one machine every time). Elsewhere, and with ``amp: false``, FP32.
BF16 keeps FP32's exponent range, so the CPU path needs no loss scaling.

Only the model's forward runs under autocast: its parameters, BatchNorm running statistics and the EMA
stay FP32 (autocast never changes a tensor in place), and the predictions are cast to FP32 before the
loss, so the task-aligned assigner, the IoU and DFL terms and the backward's first gradients are FP32.

The layout is the other half of a fast CPU step: with ``channels_last: true`` the trainer hands the model a
channels-last batch on the CPU as well (the weights stay as they are, so state dicts and checkpoints do
not change); every activation follows the input's layout, and oneDNN's depthwise convolutions, which
carry most of GhostNetV2's forward and backward, run several times faster channels-last than on
contiguous maps. A fixed rule of the setting, like the precision: never chosen by a timing.
"""

import contextlib

import torch

from gnv2.utils.cpu import has_native_bf16

PRECISIONS = ("fp32", "bf16", "fp16")
AUTOCAST_DTYPES = {"bf16": torch.bfloat16, "fp16": torch.float16}


def train_precision(amp: bool, device_type: str, flags=None) -> str:
    """'fp16' on CUDA with amp, 'bf16' on a native-BF16 CPU with amp, else 'fp32'.

    ``flags`` (an iterable of CPU flag names) stands in for /proc/cpuinfo's, for tests."""
    if not amp:
        return "fp32"
    if device_type == "cuda":
        return "fp16"
    if device_type == "cpu" and has_native_bf16(flags):
        return "bf16"
    return "fp32"


def autocast(precision: str, device_type: str):
    """The context the forward runs in: torch.autocast for 'bf16'/'fp16', nothing for 'fp32'."""
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type, dtype=AUTOCAST_DTYPES[precision])


def float_predictions(preds):
    """The model's training outputs (a list of maps, or a dict of such lists for YOLOv10) as FP32."""
    if isinstance(preds, dict):
        return {k: float_predictions(v) for k, v in preds.items()}
    if isinstance(preds, (list, tuple)):
        return type(preds)(float_predictions(p) for p in preds)
    return preds.float() if isinstance(preds, torch.Tensor) and preds.is_floating_point() else preds


def describe(precision: str, amp: bool, device_type: str) -> str:
    """One line for the log: the precision that runs, and why when amp was asked for but is not used."""
    if precision != "fp32" or not amp:
        return f"precision: {precision}" + ("" if amp else " (amp off)")
    why = "no native BF16 on this CPU (amx_bf16 / avx512_bf16)" if device_type == "cpu" else f"no AMP on {device_type}"
    return f"precision: fp32 ({why})"
