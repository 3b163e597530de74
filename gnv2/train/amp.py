"""Which precision a training step runs in, and the autocast that gives it.

``amp: true`` means FP16 autocast with a GradScaler on CUDA (as before) and BF16 autocast on a CPU that
computes BF16 in hardware (``amx_bf16`` or ``avx512_bf16`` among its flags: a CPU fact, never a timing, so
one command takes one precision on one machine every time). Elsewhere, and with ``amp: false``, FP32.
BF16 keeps FP32's exponent range, so the CPU path needs no loss scaling.

Only the model's forward runs under autocast: its parameters, BatchNorm running statistics and the EMA
stay FP32 (autocast never changes a tensor in place), and the predictions are cast to FP32 before the
loss, so the task-aligned assigner, the IoU and DFL terms and the backward's first gradients are FP32.
With ``bf16_norm: fp32`` the convolutions alone compute in BF16: ``norm_in_fp32`` hands every BatchNorm
its input in FP32, so normalisation, the activation after it, residual sums and concatenations stay FP32
and the next conv takes BF16 again. It is not the default: it helped yolov8n but not GNV2 (below).
Measured on synth240 (yolov8n, 20 epochs at 160, 3 seeds, mAP50): all-BF16 autocast 0.672 +- 0.024,
BF16 convs with FP32 normalisation 0.698 +- 0.006, FP32 0.733 +- 0.005; the casts cost 3-9% of a yolov8n step
at 160 and 23-32% of a YOLOv8s step at 320 (Sapphire Rapids, 2 cores); GNV2 on the demo's budget (12 epochs
at 128, seeds 0 and 1) reached mAP50 0.424 / 0.418 with it against 0.454 / 0.547 without.

The layout is the other half of a fast CPU step: with ``channels_last: true`` the trainer hands the model a
channels-last batch on the CPU as well (the weights stay as they are, so state dicts and checkpoints do
not change); every activation follows the input's layout, and oneDNN's depthwise convolutions, which
carry most of GhostNetV2's forward and backward, run several times faster channels-last than on
contiguous maps. A fixed rule of the setting, like the precision: never chosen by a timing.
"""

import contextlib

import torch
from torch import nn

from gnv2.utils.cpu import has_native_bf16
from gnv2.utils.errors import ConfigError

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


def _norm_input_to_fp32(_module, args):
    x = args[0]
    return (x.float(), *args[1:]) if x.dtype == torch.bfloat16 else None


def norm_in_fp32(model, precision: str, bf16_norm: str = "fp32") -> list:
    """Under 'bf16' with ``bf16_norm: fp32``, every BatchNorm of ``model`` takes its input in FP32 (see
    above); the hook handles. ``bf16_norm: bf16`` (the training default) leaves it to autocast.

    A no-op on FP32 inputs, so the EMA's copy and an FP32 forward of the same module are unchanged."""
    norm = str(bf16_norm).lower()
    if norm not in ("fp32", "bf16"):
        raise ConfigError(f"bf16_norm: {bf16_norm!r} is not supported; use fp32 or bf16")
    if precision != "bf16" or norm == "bf16":
        return []
    norms = (m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm))
    return [m.register_forward_pre_hook(_norm_input_to_fp32) for m in norms]


class GroupedConvFP32(nn.Conv2d):
    """An ``nn.Conv2d`` (same parameters and state_dict) that computes in FP32 inside a CPU autocast region."""

    def forward(self, x):
        if x.device.type == "cpu" and torch.is_autocast_enabled("cpu"):
            with torch.autocast("cpu", enabled=False):
                return super().forward(x.float())
        return super().forward(x)


def autocast_operands(x, weight):
    """``x`` and ``weight`` in the dtype the active autocast would run a conv in (unchanged outside autocast),
    for a conv computed by a custom autograd Function with autocast off."""
    if torch.is_autocast_enabled(x.device.type):
        dtype = torch.get_autocast_dtype(x.device.type)
        return x.to(dtype), weight.to(dtype)
    return x, weight


def fp32_grouped(conv: nn.Module) -> bool:
    """A grouped conv that computes in FP32 under BF16: the strided ones. oneDNN's BF16 depthwise kernels
    are fast at stride 1 (8x36x80x80 3x3: forward, input and weight gradient 0.16 / 0.21 / 0.19 ms against
    FP32's 0.22 / 0.31 / 0.29) but its strided input gradient is not (8x48x160x160 3x3 stride 2: 15.1 ms
    against 1.1; 8x72x80x80 5x5 stride 2: 13.6 against 0.3; AMD EPYC, Zen 5, 2 threads). A shape fact."""
    return type(conv) is nn.Conv2d and conv.groups > 1 and conv.stride != (1, 1)


def grouped_convs_in_fp32(model, precision: str) -> int:
    """Under 'bf16', every strided plain grouped ``nn.Conv2d`` of ``model`` (``fp32_grouped``) becomes a
    GroupedConvFP32 (only its class changes, as gnv2.train.train_kernels does), the 3x3 stride-2 depthwise
    ones its BF16 subclass of ``gnv2.train.strided_depthwise`` (FP32 only on NCHW maps); how many. Convs of a
    named fast kernel set keep their class."""
    if precision != "bf16":
        return 0
    from gnv2.train.strided_depthwise import StridedDepthwiseBF16, bf16_strided_depthwise  # it subclasses ours

    grouped = [m for m in model.modules() if fp32_grouped(m)]
    for m in grouped:
        m.__class__ = StridedDepthwiseBF16 if bf16_strided_depthwise(m) else GroupedConvFP32
    return len(grouped)


def prepare(model, precision: str, bf16_norm: str) -> None:
    """What a training step at ``precision`` needs of the model: under BF16, FP32 strided grouped convs and, with
    ``bf16_norm: fp32``, FP32 BatchNorm; nothing otherwise. Call after the conv kernels are set."""
    norm_in_fp32(model, precision, bf16_norm)
    grouped_convs_in_fp32(model, precision)


def float_predictions(preds):
    """The model's training outputs (a list of maps, or a dict of such lists for YOLOv10) as FP32."""
    if isinstance(preds, dict):
        return {k: float_predictions(v) for k, v in preds.items()}
    if isinstance(preds, (list, tuple)):
        return type(preds)(float_predictions(p) for p in preds)
    return preds.float() if isinstance(preds, torch.Tensor) and preds.is_floating_point() else preds


def describe(precision: str, amp: bool, device_type: str, bf16_norm: str) -> str:
    """One line for the log: the precision that runs, and why when amp was asked for but is not used."""
    if precision == "bf16":
        return (f"precision: bf16 (dense, stride-1 grouped and 3x3 stride-2 depthwise convs bf16; other strided "
                f"grouped convs fp32; "
                f"BatchNorm {str(bf16_norm).lower()})")
    if precision != "fp32" or not amp:
        return f"precision: {precision}" + ("" if amp else " (amp off)")
    why = "no native BF16 on this CPU (amx_bf16 / avx512_bf16)" if device_type == "cpu" else f"no AMP on {device_type}"
    return f"precision: fp32 ({why})"
