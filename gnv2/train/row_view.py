"""Row depthwise convs (1 x k) of channels-last CPU training maps, run as column convs (k x 1) of a free view.

oneDNN's weight gradient of a 1 x k depthwise conv on a channels-last map is several times slower than the
same gradient of a k x 1 one: on an AMD EPYC (Zen 5), 2 threads, 8x72x80x80, 5.1 ms against 1.4 ms in
FP32 and 9.7 ms against 0.5 ms in BF16. GhostNetV2's DFC attention has one 1 x 5 conv in every block, so
its horizontal half cost more than the rest of the gate.

A channels-last (N, C, H, W) map is an (N, H, W, C) array in memory, which is also the channels-last
(N*H, C, W, 1) map: each image row becomes an image whose pixels run down a column. A 1 x k conv of the
first (padding p along W) is the k x 1 conv of the second (padding p along its H) with the transposed
kernel, so the forward, the input gradient and the weight gradient are the k x 1 kernels of the same
library on the same memory: no copy. Outputs and input gradients come out bit for bit as the 1 x k
kernel's (measured FP32 and BF16); the weight gradient sums the same products in another order (FP32
relative difference ~1e-5 on a sum over 51 200 pixels; ``tests/train/test_row_view.py`` states the bound).
Only the class changes (parameters, state_dict and hooks are the conv's own), and the choice is a pure
function of the map's layout, never a timing: NCHW maps, evaluation and export run the plain conv.
"""

import torch
import torch.nn.functional as F
from torch import nn


def row_conv_as_column(x: torch.Tensor, weight: torch.Tensor, pad_w: int) -> torch.Tensor:
    """The depthwise 1 x k conv (stride 1, padding ``pad_w`` along W) of the channels-last map ``x``,
    computed as the k x 1 conv of its (N*H, C, W, 1) view; the output is channels-last (N, C, H, W')."""
    n, c, h, w = x.shape
    rows = x.permute(0, 2, 3, 1).reshape(n * h, w, 1, c).permute(0, 3, 1, 2)
    y = F.conv2d(rows, weight.transpose(2, 3), None, 1, (pad_w, 0), 1, c)
    return y.permute(0, 2, 3, 1).reshape(n, h, y.shape[2], c).permute(0, 3, 1, 2)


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
    return (conv.padding[0] == 0 and conv.training and torch.is_grad_enabled() and x.device.type == "cpu"
            and x.dim() == 4 and x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous())


class RowViewConv2d(nn.Conv2d):
    """An ``nn.Conv2d`` (1 x k depthwise; same parameters and state_dict) whose channels-last CPU training
    forward runs as the k x 1 conv of the rows' view; anything else runs the stock forward."""

    def forward(self, x):
        if takes_row_view(self, x):
            return row_conv_as_column(x, self.weight, self.padding[1])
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
