"""Row depthwise convs (1 x k) of channels-last CPU training maps, run as column convs (k x 1) of a free view.

oneDNN's weight gradient of a 1 x k depthwise conv on a channels-last map is several times slower than the
same gradient of a k x 1 one: on an AMD EPYC (Zen 5), 2 threads, 8x72x80x80, 5.1 ms against 1.4 ms in
FP32 and 9.7 ms against 0.5 ms in BF16. GhostNetV2's DFC attention has one 1 x 5 conv in every block, so
its horizontal half cost more than the rest of the gate.

A channels-last (N, C, H, W) map is an (N, H, W, C) array in memory, which is also the channels-last
(N*H, C, W, 1) map: each image row becomes an image whose pixels run down a column. A 1 x k conv of the
first (padding p along W) is the k x 1 conv of the second (padding p along its H) with the transposed
kernel, so any of the forward, the input gradient and the weight gradient can run as the k x 1 kernel of
the same library on the same memory: no copy. Only the weight gradient takes the view (``_RowConv``): the
1 x k forward and input gradient are faster than the view's, so outputs and input gradients are the stock
conv's bit for bit (in-process A/B of GNV2 training steps against the view for all three: 0.98x FP32,
0.99x BF16); the weight gradient sums the same products in another order (FP32
relative difference ~1e-5 on a sum over 51 200 pixels; ``tests/train/test_row_view.py`` states the bound).
Only the class changes (parameters, state_dict and hooks are the conv's own), and the choice is a pure
function of the map's layout, never a timing: NCHW maps, evaluation and export run the plain conv.
"""

import torch
import torch.nn.functional as F
from torch import nn

from gnv2.train.amp import autocast_operands
from gnv2.train.layout import channels_last_cpu_map


def rows_view(x: torch.Tensor) -> torch.Tensor:
    """The channels-last (N*H, C, W, 1) view of the channels-last map ``x`` (N, C, H, W): the same memory."""
    n, c, h, w = x.shape
    return x.permute(0, 2, 3, 1).reshape(n * h, w, 1, c).permute(0, 3, 1, 2)


class _RowConv(torch.autograd.Function):
    """The 1 x k depthwise conv with its weight gradient taken through the rows' view.

    Only the weight gradient is slow in the 1 x k kernels: their forward and input gradient are faster than
    the view's k x 1 ones (8x72x80x80: 0.68 / 0.67 against 0.97 / 1.02 ms FP32, 0.22 / 0.28 against
    0.81 / 0.85 ms BF16), so those run on the map itself and match the stock conv bit for bit."""

    @staticmethod
    def forward(ctx, x, weight, pad_w):
        ctx.save_for_backward(x, weight)
        ctx.pad_w = pad_w
        return F.conv2d(x, weight, None, 1, (0, pad_w), 1, x.shape[1])

    @staticmethod
    def backward(ctx, dy):
        x, weight = ctx.saved_tensors
        c, pad_w, conv_backward = x.shape[1], ctx.pad_w, torch.ops.aten.convolution_backward
        dy = dy.contiguous(memory_format=torch.channels_last)
        dx = dw = None
        if ctx.needs_input_grad[0]:
            dx = conv_backward(dy, x, weight, None, [1, 1], [0, pad_w], [1, 1], False, [0, 0], c,
                               [True, False, False])[0]
        if ctx.needs_input_grad[1]:
            dw = conv_backward(rows_view(dy), rows_view(x), weight.transpose(2, 3), None, [1, 1], [pad_w, 0],
                               [1, 1], False, [0, 0], c, [False, True, False])[1].transpose(2, 3)
        return dx, dw, None


def row_conv(x: torch.Tensor, weight: torch.Tensor, pad_w: int) -> torch.Tensor:
    """The depthwise 1 x k conv of a channels-last training map, in the dtype autocast would run it in."""
    x, weight = autocast_operands(x, weight)
    with torch.autocast(x.device.type, enabled=False):
        return _RowConv.apply(x, weight, pad_w)


def is_row_depthwise(conv: nn.Module) -> bool:
    """1 x k (k > 1) depthwise, stride 1, no dilation, no bias, zero padding given per side."""
    return (isinstance(conv, nn.Conv2d) and conv.kernel_size[0] == 1 and conv.kernel_size[1] > 1
            and conv.groups == conv.in_channels == conv.out_channels and conv.stride == (1, 1)
            and conv.dilation == (1, 1) and conv.bias is None and conv.padding_mode == "zeros"
            and isinstance(conv.padding, tuple))


def row_view_eligible(conv: nn.Module) -> bool:
    """A row depthwise conv with no padding along H (the view's rows are one pixel high)."""
    return is_row_depthwise(conv) and conv.padding[0] == 0


def takes_row_view(conv: nn.Conv2d, x: torch.Tensor) -> bool:
    """A training step's channels-last CPU map (4-D, not also NCHW-contiguous) into a conv with no H padding."""
    return conv.padding[0] == 0 and conv.training and torch.is_grad_enabled() and channels_last_cpu_map(x)


class RowViewConv2d(nn.Conv2d):
    """An ``nn.Conv2d`` (1 x k depthwise; same parameters and state_dict) whose channels-last CPU training
    forward runs as the k x 1 conv of the rows' view; anything else runs the stock forward."""

    def forward(self, x):
        if takes_row_view(self, x):
            return row_conv(x, self.weight, self.padding[1])
        return super().forward(x)


def use_row_view(model: nn.Module) -> int:
    """Switch every eligible plain ``nn.Conv2d`` of ``model`` to ``RowViewConv2d`` in place; returns how many
    convs take the view (the ``row-depthwise`` kernel set's convs, ``gnv2.train.train_kernels``, do as well and
    keep their class). Call it before wrapping the model in DDP.
    """
    for module in model.modules():
        if type(module) is nn.Conv2d and row_view_eligible(module):
            module.__class__ = RowViewConv2d
    return sum(isinstance(module, RowViewConv2d) for module in model.modules())


def describe_row_view(count: int, device_type: str) -> str:
    """One line for the log: how many 1 x k depthwise convs run as column convs of a view."""
    if device_type != "cpu" or not count:
        return "row depthwise convs: stock kernels"
    return f"row depthwise convs: 1xk as kx1 of the rows' view on channels-last CPU maps ({count} convs)"
