"""VanillaNet (Chen et al., "VanillaNet: the Power of Minimalism in Deep Learning", NeurIPS 2023).

A VanillaNet has no shortcuts and no attention: a 4x4 stride-4 patchify stem, then stages of one 1x1 conv,
max-pooling and an activation. Two ideas make such a shallow net train well:

- the *series-informed activation*: ReLU followed by a learnable (2n+1)x(2n+1) depthwise conv (+ BN), i.e. a
  weighted sum of shifted activations, which gives each non-linearity a spatial neighbourhood;
- *deep training*: each conv is trained as two convs with a leaky ReLU between them whose negative slope
  ``act_learn`` is annealed from 0 (a real ReLU) to 1 (the identity) over training, after which the pair is
  linear and ``fuse()`` merges it into one conv (plus every BN folded). ``set_deep_training(model, p)`` sets
  the slope from training progress ``p`` in [0, 1]; the default 1.0 is the end state, where the training form
  and the fused deploy form compute the same function. With ``act_learn < 1`` fuse() only folds the BNs.

Row: ``VanillaNet`` [width, act_num] -- VanillaNet-5 (stem + three stride-2 stages: strides 4, 8, 16, 32) with
channel widths ``width`` x (512, 1024, 2048, 4096); returns the stride 8/16/32 maps for ``Index`` rows.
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
    """conv1 (k x k, stride s) -> leaky_relu(act_learn) -> 1x1 conv2 -> max-pool -> series activation."""

    def __init__(self, c1, c_mid, c2, k=1, s=1, pool=1, act_num=3):
        super().__init__()
        self.conv1 = Conv(c1, c_mid, k, s, 0, act=False)
        self.conv2 = Conv(c_mid, c2, 1, act=False)
        self.pool = nn.MaxPool2d(pool) if pool > 1 else nn.Identity()
        self.act = SeriesActivation(c2, act_num)
        self.register_buffer("act_learn", torch.tensor(1.0))

    def forward(self, x):
        x = self.conv1(x)
        if self.conv2 is not None:
            x = self.conv2(torch.maximum(x, x * self.act_learn))  # leaky ReLU with slope act_learn in [0, 1]
        return self.act(self.pool(x))

    def fuse(self):
        """Fold BNs; once the leaky ReLU is the identity, merge conv2 o conv1 into one conv."""
        self.conv1.fuse()
        if self.conv2 is None or float(self.act_learn) != 1.0:
            return self
        inner, outer = self.conv1.conv, self.conv2.fuse().conv
        w2 = outer.weight.detach().flatten(1)  # (c2, c_mid)
        merged = nn.Conv2d(inner.in_channels, outer.out_channels, inner.kernel_size, inner.stride, inner.padding,
                           bias=True).to(inner.weight.device)
        merged.weight.data.copy_(torch.einsum("om,mikl->oikl", w2, inner.weight.detach()))
        merged.bias.data.copy_(w2 @ inner.bias.detach() + outer.bias.detach())
        self.conv1.conv, self.conv2 = merged, None
        return self


def set_deep_training(model, progress):
    """VanillaNet's deep-training schedule: leaky-ReLU slope = progress (0 at the start, 1 at the end)."""
    value = float(min(max(progress, 0.0), 1.0))
    for m in model.modules():
        if isinstance(m, VanillaBlock):
            m.act_learn.fill_(value)


@register
class VanillaNet(WholeBackbone, nn.Module):
    """VanillaNet-5 feature extractor: 4x4/4 stem, then three [1x1 conv, 2x2 max-pool, series act] stages."""

    def __init__(self, width=0.125, act_num=3):
        super().__init__()
        dims = [max(8, int(d * width)) for d in VANILLANET5_DIMS]
        self.stem = VanillaBlock(3, dims[0], dims[0], k=4, s=4, act_num=act_num)
        self.stages = nn.ModuleList(
            VanillaBlock(c1, c1, c2, pool=2, act_num=act_num) for c1, c2 in zip(dims[:-1], dims[1:])
        )
        self.channels = dims[1:]

    def forward(self, x):
        return self.run_tapped(x, self.stages)
