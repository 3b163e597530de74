"""3x3 stride-2 depthwise convs under CPU BF16 autocast, their input gradient through a stride-1 conv.

oneDNN's BF16 input gradient of a strided depthwise conv is 14-40x slower than FP32's (8x48x160x160 3x3
stride 2: 15.1 against 1.1 ms, AMD EPYC, Zen 5, 2 threads), so ``gnv2.train.amp`` ran those convs in
FP32, paying two casts of the full-resolution map (x to FP32 forward, its gradient back to BF16). For the
3x3 ones its BF16 forward and weight gradient are fast, and the input gradient of a stride-s conv is
the stride-1 correlation of the zero-upsampled output gradient (``dy`` at every s-th pixel) with the
flipped kernel: a stride-1 BF16 depthwise forward, one of oneDNN's fast kernels. In FP32 that route
gives the strided kernel's input gradient to float rounding (the same one to four products a pixel, summed
in another order; ``tests/train/test_strided_depthwise.py``); in BF16 it rounds once, as the other BF16
convs do. 8x48x160x160: 1.9 ms forward and backward against 4.5 ms for the FP32 island with its casts.
The 5x5 ones stay FP32: their BF16 weight gradient is slow at either stride. Only the class changes
(parameters, state_dict, hooks); outside autocast, in evaluation and export, the stock conv runs. A rule of the conv's shape, never a timing.
"""

import torch
import torch.nn.functional as F
from torch import nn

from gnv2.train.amp import GroupedConvFP32, autocast_operands
from gnv2.train.layout import channels_last_cpu_map


def bf16_strided_depthwise(conv: nn.Module) -> bool:
    """3x3 depthwise, stride 2 both ways, padding 1, no dilation or bias, zero padding."""
    return (type(conv) is nn.Conv2d and conv.kernel_size == (3, 3) and conv.stride == (2, 2)
            and conv.padding == (1, 1) and conv.dilation == (1, 1) and conv.bias is None
            and conv.groups == conv.in_channels == conv.out_channels and conv.padding_mode == "zeros")


def upsampled_input_grad(dy: torch.Tensor, weight: torch.Tensor, shape) -> torch.Tensor:
    """The input gradient of the stride-2, padding-1, 3x3 depthwise conv of an input of ``shape``: the
    stride-1 conv of ``dy`` spread over every second pixel (zeros between) with the flipped kernel."""
    n, c, h, w = shape
    up = torch.zeros((n, h, w, c), dtype=dy.dtype, device=dy.device).permute(0, 3, 1, 2)  # channels-last
    up[:, :, ::2, ::2] = dy
    return F.conv2d(up, weight.flip(2, 3), None, 1, 1, 1, c)


class _StridedDepthwise(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight):
        ctx.save_for_backward(x, weight)
        return F.conv2d(x, weight, None, 2, 1, 1, x.shape[1])

    @staticmethod
    def backward(ctx, dy):
        x, weight = ctx.saved_tensors
        dy = dy.contiguous(memory_format=torch.channels_last)
        dx = upsampled_input_grad(dy, weight, x.shape) if ctx.needs_input_grad[0] else None
        dw = None
        if ctx.needs_input_grad[1]:
            dw = torch.ops.aten.convolution_backward(dy, x, weight, None, [2, 2], [1, 1], [1, 1], False, [0, 0],
                                                     x.shape[1], [False, True, False])[1]
        return dx, dw


class StridedDepthwiseBF16(GroupedConvFP32):
    """A ``GroupedConvFP32`` (3x3 stride-2 depthwise; same parameters and state_dict) whose CPU autocast training
    forward on a channels-last map runs in the autocast dtype with the input gradient above; NCHW maps keep the
    FP32 island, and outside autocast the stock conv runs."""

    def forward(self, x):
        if channels_last_cpu_map(x) and torch.is_autocast_enabled("cpu") and torch.is_grad_enabled():
            x, weight = autocast_operands(x, self.weight)
            with torch.autocast("cpu", enabled=False):
                return _StridedDepthwise.apply(x, weight)
        return super().forward(x)
