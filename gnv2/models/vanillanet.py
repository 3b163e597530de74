"""VanillaNet (Chen et al., "VanillaNet: the Power of Minimalism in Deep Learning", NeurIPS 2023).

A VanillaNet has no shortcuts and no attention: a 4x4 stride-4 patchify stem, then stages of one 1x1 conv,
max-pooling and an activation. Its *series-informed activation* is a ReLU followed by a learnable
(2n+1)x(2n+1) depthwise conv (+ BN), a weighted sum of shifted activations that gives each non-linearity
a spatial neighbourhood. Each conv is trained as the paper's pair (conv1, then a 1x1 conv2) in the end
state of the paper's *deep training*: nothing between the two (gnv2 does not anneal the paper's leaky ReLU
between them over the epochs), so the pair is linear and ``fuse()`` merges it into one conv.

Row: ``VanillaNet`` [width, taps, act_num] -- VanillaNet-5 (stem + three stride-2 stages: strides 4, 8, 16, 32)
with channel widths ``width`` x (512, 1024, 2048, 4096); taps index the stages (default: all three, the
stride 8/16/32 maps) for ``Index`` rows.
"""

import torch
from torch import nn

from gnv2.models.conv import Conv
from gnv2.models.registry import WholeBackbone, register

VANILLANET5_DIMS = (512, 1024, 2048, 4096)


class SeriesActivation(nn.Module):
    """ReLU, then a depthwise (2n+1)x(2n+1) conv + BN over the activated map (the series of shifted ReLUs)."""

    def __init__(self, c, n=3):
        super().__init__()
        self.relu = nn.ReLU()
        self.mix = Conv(c, c, 2 * n + 1, 1, g=c, act=False)

    def forward(self, x):
        return self.mix(self.relu(x))


class VanillaBlock(nn.Module):
    """conv1 (k x k, stride s) -> 1x1 conv2 -> max-pool -> series activation."""

    def __init__(self, c1, c_mid, c2, k=1, s=1, pool=1, act_num=3):
        super().__init__()
        self.conv1 = Conv(c1, c_mid, k, s, 0, act=False)
        self.conv2 = Conv(c_mid, c2, 1, act=False)
        self.pool = nn.MaxPool2d(pool) if pool > 1 else nn.Identity()
        self.act = SeriesActivation(c2, act_num)

    def forward(self, x):
        x = self.conv1(x)
        if self.conv2 is not None:
            x = self.conv2(x)
        return self.act(self.pool(x))

    def fuse(self):
        """Fold the BNs and merge the linear pair conv2 o conv1 into one conv."""
        self.conv1.fuse()
        if self.conv2 is None:
            return self
        inner, outer = self.conv1.conv, self.conv2.fuse().conv
        w2 = outer.weight.detach().flatten(1)  # (c2, c_mid)
        merged = nn.Conv2d(inner.in_channels, outer.out_channels, inner.kernel_size, inner.stride, inner.padding,
                           bias=True).to(inner.weight.device)
        merged.weight.data.copy_(torch.einsum("om,mikl->oikl", w2, inner.weight.detach()))
        merged.bias.data.copy_(w2 @ inner.bias.detach() + outer.bias.detach())
        self.conv1.conv, self.conv2 = merged, None
        return self


@register
class VanillaNet(WholeBackbone, nn.Module):
    """VanillaNet-5 feature extractor: 4x4/4 stem, then three [1x1 conv, 2x2 max-pool, series act] stages."""

    def __init__(self, width=0.125, taps=(0, 1, 2), act_num=3):
        super().__init__()
        dims = [max(8, int(d * width)) for d in VANILLANET5_DIMS]
        self.stem = VanillaBlock(3, dims[0], dims[0], k=4, s=4, act_num=act_num)
        self.blocks = nn.ModuleList(  # one per stage
            VanillaBlock(c1, c1, c2, pool=2, act_num=act_num) for c1, c2 in zip(dims[:-1], dims[1:])
        )
        self.channels = dims[1:]
        self.taps = tuple(taps)
