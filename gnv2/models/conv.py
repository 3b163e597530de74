"""Convolution building blocks shared by every family: Conv (conv + BN + SiLU), depthwise conv, Concat,
Upsample and Index (picks one map of a multi-output backbone row)."""

import torch
from torch import nn

from gnv2.models.registry import ScaledOut, register


def autopad(k, p=None, d=1):
    """'Same' padding for odd kernels (with dilation), as YOLO uses everywhere."""
    if d > 1:
        k = d * (k - 1) + 1 if isinstance(k, int) else [d * (x - 1) + 1 for x in k]
    if p is None:
        p = k // 2 if isinstance(k, int) else [x // 2 for x in k]
    return p


def fuse_conv_bn(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    """Fold an inference-mode BatchNorm into the preceding convolution (returns a new conv with bias)."""
    fused = nn.Conv2d(
        conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding,
        dilation=conv.dilation, groups=conv.groups, bias=True,
    ).to(conv.weight.device)
    scale = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
    fused.weight.data.copy_(conv.weight.detach() * scale.view(-1, 1, 1, 1))
    bias = conv.bias.detach() if conv.bias is not None else torch.zeros_like(bn.running_mean)
    fused.bias.data.copy_((bias - bn.running_mean) * scale + bn.bias.detach())
    fused.requires_grad_(conv.weight.requires_grad)
    return fused


def fuse_children(module: nn.Module) -> nn.Module:
    """Call ``fuse()`` on every submodule of ``module`` that has one, children before parents (not on ``module``)."""
    for m in reversed(list(module.modules())):
        if m is not module and callable(getattr(m, "fuse", None)):
            m.fuse()
    return module


def slice_conv2d(conv: nn.Conv2d, out=slice(None), inp=slice(None), bias=True) -> nn.Conv2d:
    """A copy of ``conv`` keeping output channels ``out`` and, for a dense conv, input channels ``inp`` (a
    depthwise conv keeps ``out`` of both); its bias sliced too, or dropped with ``bias=False``."""
    depthwise = conv.groups > 1
    if depthwise and not conv.groups == conv.in_channels == conv.out_channels:
        raise ValueError(f"slice_conv2d: a grouped conv that is not depthwise ({conv})")
    w = conv.weight[out] if depthwise else conv.weight[out, inp]
    c_in = w.shape[0] if depthwise else w.shape[1]
    new = nn.Conv2d(c_in, w.shape[0], conv.kernel_size, conv.stride, conv.padding, conv.dilation,
                    w.shape[0] if depthwise else 1, bias=bias and conv.bias is not None)
    new.weight.data.copy_(w)
    if new.bias is not None:
        new.bias.data.copy_(conv.bias[out])
    return new.requires_grad_(conv.weight.requires_grad)


@register
class Conv(ScaledOut, nn.Module):
    """Conv2d (no bias) + BatchNorm + SiLU; ``fuse()`` folds the BN for deployment."""

    def __init__(self, c1, c2, k=1, s=1, p=None, g=1, d=1, act=True):
        super().__init__()
        self.conv = nn.Conv2d(c1, c2, k, s, autopad(k, p, d), groups=g, dilation=d, bias=False)
        self.bn = nn.BatchNorm2d(c2, eps=1e-3, momentum=0.03)
        if act is True:
            self.act = nn.SiLU()
        elif isinstance(act, nn.Module):
            self.act = act
        else:
            self.act = nn.Identity()

    def forward(self, x):
        return self.act(self.bn(self.conv(x)))

    def fuse(self):
        if isinstance(self.bn, nn.BatchNorm2d):
            self.conv = fuse_conv_bn(self.conv, self.bn)
            self.bn = nn.Identity()
        return self


@register
class DWConv(Conv):
    """Depthwise-style Conv: groups = gcd(c1, c2)."""

    def __init__(self, c1, c2, k=1, s=1, d=1, act=True):
        import math

        super().__init__(c1, c2, k, s, g=math.gcd(c1, c2), d=d, act=act)


@register
class Concat(nn.Module):
    """Concatenate the maps of several ``from`` rows along ``dim`` (channels)."""

    def __init__(self, dim=1):
        super().__init__()
        self.d = dim

    @classmethod
    def from_row(cls, ch, args, n, scale):
        return cls(*args), sum(ch)

    def forward(self, xs):
        return torch.cat(xs, self.d)


@register
class Upsample(nn.Upsample):
    """nn.Upsample as a row: ``[None, 2, "nearest"]`` keeps the channel count."""

    @classmethod
    def from_row(cls, ch, args, n, scale):
        return cls(*args), ch[0]


@register
class Index(nn.Module):
    """Select output ``i`` of a row that returns several maps (e.g. a backbone's P3/P4/P5)."""

    def __init__(self, index=0):
        super().__init__()
        self.index = index

    @classmethod
    def from_row(cls, ch, args, n, scale):
        (index,) = args
        c_in = ch[0]
        if not isinstance(c_in, (list, tuple)):
            raise ValueError("Index needs a 'from' row that returns several maps")
        return cls(index), c_in[index]

    def forward(self, xs):
        return xs[self.index]
