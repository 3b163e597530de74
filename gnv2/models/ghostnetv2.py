"""GhostNetV2 (Tang et al., "GhostNetV2: Enhance Cheap Operation with Long-Range Attention", NeurIPS 2022).

A Ghost module makes half of its output with a 1x1 conv and the other half with a cheap depthwise conv of
that half. GhostNetV2 adds DFC attention: a gate computed on a 2x average-pooled copy of the input by a 1x1
conv and two depthwise "fully connected" convs (1x5 horizontal, 5x1 vertical), squashed by a sigmoid and
nearest-upsampled, so each output pixel sees a long-range (cross-shaped) context at a fraction of the cost of
self-attention.

Rows this file registers:
- ``GhostConvV2`` [c2, k, s, dfc]: a Ghost module (with DFC by default) usable in place of ``Conv``.
- ``C2fGhostV2`` [c2, shortcut]: YOLOv8's C2f whose inner blocks are GhostNetV2 bottlenecks.
- ``GhostNetV2`` [width, taps, dfc_down]: the ImageNet feature extractor (stem 16, stages to 160 channels), returning
  the maps at strides 8/16/32 for ``Index`` rows. It keeps its own width multiplier and ignores the YOLO
  scale, the way a timm backbone would.
"""

import math

import torch.nn.functional as F
from torch import nn

from gnv2.models.block import C2f
from gnv2.models.conv import Conv, fuse_children, slice_conv2d
from gnv2.models.layers import SqueezeExcite, cat_channels, round_channels
from gnv2.models.registry import ScaledOut, WholeBackbone, register


def _relu_or_none(act):
    return nn.ReLU() if act else False


class DFCAttention(nn.Module):
    """The decoupled fully connected gate: logits on a ``down``x average-pooled map -> sigmoid -> upsample.

    ``down=2`` is GhostNetV2's choice (a quarter of the cost); ``down=1`` computes the gate at full resolution
    with the same weights (see the GNV2 model YAMLs for why they use it).
    """

    def __init__(self, c1, c2, k=1, s=1, down=2, long_k=5):
        super().__init__()
        self.down = down
        self.reduce = Conv(c1, c2, k, s, act=False)
        self.horizontal = Conv(c2, c2, (1, long_k), 1, g=c2, act=False)
        self.vertical = Conv(c2, c2, (long_k, 1), 1, g=c2, act=False)

    def forward(self, x, out_hw):
        if self.down > 1:
            x = F.avg_pool2d(x, kernel_size=self.down, stride=self.down)
        gate = self.vertical(self.horizontal(self.reduce(x))).sigmoid()
        return gate if tuple(gate.shape[-2:]) == tuple(out_hw) else F.interpolate(gate, size=out_hw, mode="nearest")


@register
class GhostConvV2(ScaledOut, nn.Module):
    """Ghost module V2: primary conv to ceil(c2/2) maps, a cheap depthwise conv for the rest, times DFC gate.

    ``act`` uses ReLU as GhostNet does; ``dfc=False`` gives the original GhostNet (V1) module; ``dfc_down`` is
    the DFC gate's pooling factor (2 in the paper).
    """

    def __init__(self, c1, c2, k=1, s=1, dfc=True, dfc_down=2, act=True, dw=3):
        super().__init__()
        self.c2 = c2
        c_init = math.ceil(c2 / 2)
        self.primary = Conv(c1, c_init, k, s, act=_relu_or_none(act))
        self.cheap = Conv(c_init, c_init, dw, 1, g=c_init, act=_relu_or_none(act))
        self.dfc = DFCAttention(c1, c2, k, s, dfc_down) if dfc else None

    def forward(self, x):
        y = self.expand(self.primary(x))
        return y if self.dfc is None else y * self.dfc(x, y.shape[-2:])

    def expand(self, y1):
        """The module's output before the gate, from its primary half ``y1``."""
        return cat_channels((y1, self.cheap(y1)), self.training)[:, : self.c2]  # dense gradients (layers.py)

    def gate(self, x):
        """The DFC gate alone (for inspection): values in (0, 1), shaped like the output."""
        y = self.primary(x)
        return self.dfc(x, y.shape[-2:])


class GhostBottleneckV2(nn.Module):
    """GhostNetV2 bottleneck: Ghost(+DFC) expand -> [depthwise stride-s conv] -> [SE] -> Ghost project."""

    def __init__(self, c1, c_mid, c2, k=3, s=1, se_ratio=0.0, dfc=True, dfc_down=2, shortcut=True):
        super().__init__()
        self.ghost1 = GhostConvV2(c1, c_mid, dfc=dfc, dfc_down=dfc_down, act=True)
        self.conv_dw = Conv(c_mid, c_mid, k, s, g=c_mid, act=False) if s > 1 else nn.Identity()
        self.se = SqueezeExcite(c_mid, round_channels(c_mid * se_ratio, 4)) if se_ratio else nn.Identity()
        self.ghost2 = GhostConvV2(c_mid, c2, dfc=False, act=False)
        if not shortcut:
            self.shortcut = None
        elif c1 == c2 and s == 1:
            self.shortcut = nn.Identity()
        else:  # downsampling / widening shortcut: depthwise k x k stride s, then 1x1
            self.shortcut = nn.Sequential(Conv(c1, c1, k, s, g=c1, act=False), Conv(c1, c2, 1, act=False))
        self.halves = None  # the deploy form's concat-free path (fuse)

    def forward(self, x):
        if getattr(self, "halves", None) is None:  # (a module pickled before this attribute has none)
            y = self.ghost2(self.se(self.conv_dw(self.ghost1(x))))
        else:
            a = self.ghost1.primary(x)
            y = self.ghost2.expand(self.halves(a, self.ghost1.cheap(a)))
        return y if self.shortcut is None else y + self.shortcut(x)

    def fuse(self):
        """Deploy form (after its convs are fused): without a DFC gate or SE, ghost1's two halves skip their concat.

        The concat feeds only per-channel and 1x1 convs, so the halves go to them apart (``HalvesToProjection``):
        OpenVINO runs such channel concats with its reference kernel (halves of 8-24 channels are not whole
        vector blocks; 0.2 ms each for blocks 0-1 of GNV2's INT8 IR at 320). Interleaved A/B of GNV2 with and
        without it (AMD EPYC, Zen 5, 2 threads, paired ratios): OpenVINO INT8 1.00 / 0.99x at 320 and 0.97x at
        640, OpenVINO FP32 / BF16 0.985 / 0.99x and ONNX Runtime 0.98x at 320. The parameters are split in
        slices (same count), the values equal to float rounding (the 1x1 conv's sum is taken in two parts)."""
        fuse_children(self)  # its convs first (a no-op under Model.fuse, which has fused them already)
        if _splittable(self):
            self.halves = HalvesToProjection(self.conv_dw, self.ghost2.primary, self.ghost1.primary.conv.out_channels)
            self.conv_dw, self.ghost2.primary = nn.Identity(), nn.Identity()  # their weights live in ``halves``
        return self


def _splittable(block) -> bool:
    """A fused bottleneck whose ghost1 has no gate, no SE after it and a dense 1x1 primary conv in ghost2."""
    g1, pw = block.ghost1, block.ghost2.primary
    fused = all(isinstance(c.bn, nn.Identity) for c in (g1.primary, g1.cheap, pw))
    dw_ok = isinstance(block.conv_dw, nn.Identity) or isinstance(getattr(block.conv_dw, "bn", None), nn.Identity)
    return (getattr(block, "halves", None) is None and g1.dfc is None and isinstance(block.se, nn.Identity)
            and fused and dw_ok and pw.conv.kernel_size == (1, 1) and pw.conv.groups == 1)


class HalvesToProjection(nn.Module):
    """[depthwise conv ->] 1x1 conv of ``cat(a, b)``, computed from the halves ``a`` and ``b`` apart:
    ``pw(dw(cat(a, b))) = pw_a(dw_a(a)) + pw_b(dw_b(b))``, the weights split by input channel."""

    def __init__(self, conv_dw, primary, c_a):
        super().__init__()
        mid = primary.conv.in_channels
        self.dw_a = self.dw_b = None
        if not isinstance(conv_dw, nn.Identity):
            self.dw_a = slice_conv2d(conv_dw.conv, slice(0, c_a))
            self.dw_b = slice_conv2d(conv_dw.conv, slice(c_a, mid))
            self.dw_act = conv_dw.act
        self.pw_a = slice_conv2d(primary.conv, inp=slice(0, c_a))
        self.pw_b = slice_conv2d(primary.conv, inp=slice(c_a, mid), bias=False)
        self.act, self.c_b = primary.act, mid - c_a

    def forward(self, a, b):
        b = b[:, : self.c_b]
        if self.dw_a is not None:
            a, b = self.dw_act(self.dw_a(a)), self.dw_act(self.dw_b(b))
        return self.act(self.pw_a(a) + self.pw_b(b))


@register
class C2fGhostV2(C2f):
    """C2f whose inner blocks are GhostNetV2 bottlenecks (expansion 1, DFC on, no SE): a light C2f."""

    def make_block(self, c, shortcut, g):
        return GhostBottleneckV2(c, c, c, k=3, s=1, dfc=True, shortcut=shortcut)


# GhostNet(V2) 1.0x stage table (Han et al. 2020, Table 7; unchanged in V2): kernel, expansion size,
# output channels, SE ratio, stride. One tuple per bottleneck.
GHOSTNET_BLOCKS = (
    (3, 16, 16, 0.0, 1),
    (3, 48, 24, 0.0, 2), (3, 72, 24, 0.0, 1),
    (5, 72, 40, 0.25, 2), (5, 120, 40, 0.25, 1),
    (3, 240, 80, 0.0, 2), (3, 200, 80, 0.0, 1), (3, 184, 80, 0.0, 1), (3, 184, 80, 0.0, 1),
    (3, 480, 112, 0.25, 1), (3, 672, 112, 0.25, 1),
    (5, 672, 160, 0.25, 2), (5, 960, 160, 0.0, 1), (5, 960, 160, 0.25, 1), (5, 960, 160, 0.0, 1),
    (5, 960, 160, 0.25, 1),
)


@register
class GhostNetV2(WholeBackbone, nn.Module):
    """GhostNetV2 feature extractor: 3x3 stride-2 stem (16 ch, ReLU) and the bottlenecks up to ``max(taps)``.

    ``taps`` are block indices whose outputs are returned. The default (4, 10, 11) takes the last block at
    strides 8 and 16 (40 and 112 channels) and the first 160-channel block at stride 32, so the four
    960-expansion blocks of the last stage (2.2 M params) and the classifier are not built. timm's
    ``features_only`` taps the *first* block of each stride instead (3, 5, 11: 40/80/160 channels); both
    need the same blocks, so only the neck's input widths differ. As in the paper the first two bottlenecks
    are plain Ghost bottlenecks (no DFC).
    """

    def __init__(self, width=1.0, taps=(4, 10, 11), dfc_down=2):
        super().__init__()
        c_stem = round_channels(16 * width, 4)
        self.stem = Conv(3, c_stem, 3, 2, act=nn.ReLU())
        blocks, c_in, self.channels = [], c_stem, []
        for i, (k, exp, c, se, s) in enumerate(GHOSTNET_BLOCKS[: max(taps) + 1]):
            c_out = round_channels(c * width, 4)
            c_mid = round_channels(exp * width, 4)
            blocks.append(GhostBottleneckV2(c_in, c_mid, c_out, k, s, se, dfc=i > 1, dfc_down=dfc_down))
            c_in = c_out
            self.channels.append(c_out)
        self.blocks = nn.ModuleList(blocks)
        self.taps = tuple(taps)
