"""Small layers the backbone families share: timm-style channel rounding, squeeze-excitation, a channel concat.

GhostNetV2 and EfficientNet both round channel counts to the *nearest* multiple of a divisor (never more
than 10% below the target), unlike YOLO's round-up ``make_divisible``; both gate channels with an SE block
that differs only in its activation and gate, so one class with two knobs serves both.
"""

import torch
from torch import nn


class _ChannelCat(torch.autograd.Function):
    """torch.cat on dim 1 whose backward hands each input a dense gradient in the output's layout."""

    @staticmethod
    def forward(ctx, *xs):
        ctx.widths = [x.shape[1] for x in xs]
        return torch.cat(xs, 1)

    @staticmethod
    def backward(ctx, grad):
        fmt = torch.channels_last if grad.is_contiguous(memory_format=torch.channels_last) else torch.contiguous_format
        return tuple(g.contiguous(memory_format=fmt) for g in grad.split(ctx.widths, 1))


def cat_channels(xs, training):
    """``torch.cat(xs, 1)``, the same values; while ``training`` (with grad), each input's gradient comes back dense.

    torch.cat's own backward gives each input a channel slice of the output's gradient. On a channels-last
    map that slice is strided (C of every pixel, then a gap), and an elementwise backward reading it with a
    dense tensor, as a ReLU's does, runs one short inner loop per pixel: on an AMD EPYC (Zen 5), 2 threads,
    the ReLU backward of a 8x24x160x160 map took 3.5 ms (FP32) / 11.0 ms (BF16) on the slice against
    0.5 / 0.6 ms for a dense copy of it plus the dense ReLU backward. Outside training (eval, no grad, export)
    it is torch.cat itself.
    """
    if training and torch.is_grad_enabled() and any(x.requires_grad for x in xs):
        return _ChannelCat.apply(*xs)
    return torch.cat(xs, 1)


def round_channels(v, divisor=4, min_value=None):
    """Nearest multiple of ``divisor``, bumped up one step when that would lose more than 10% (timm rule)."""
    min_value = min_value or divisor
    new_v = max(min_value, int(v + divisor / 2) // divisor * divisor)
    return new_v + divisor if new_v < 0.9 * v else new_v


class SqueezeExcite(nn.Module):
    """Squeeze-and-excitation (Hu et al., 2018): a per-channel gate from a two-layer MLP on the pooled map.

    GhostNet uses ReLU + hard-sigmoid, EfficientNet SiLU + sigmoid; ``rd_channels`` is the bottleneck width.
    """

    def __init__(self, c, rd_channels, act=nn.ReLU, gate=nn.Hardsigmoid):
        super().__init__()
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.reduce = nn.Conv2d(c, rd_channels, 1, bias=True)
        self.act = act()
        self.expand = nn.Conv2d(rd_channels, c, 1, bias=True)
        self.gate = gate()

    def forward(self, x):
        return x * self.gate(self.expand(self.act(self.reduce(self.pool(x)))))
