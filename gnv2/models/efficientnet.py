"""EfficientNet (Tan & Le, "EfficientNet: Rethinking Model Scaling for CNNs", ICML 2019) as a feature extractor.

An MBConv block is MobileNetV2's inverted residual -- 1x1 expansion, k x k depthwise conv, squeeze-excitation
(bottleneck = 1/4 of the block's *input* width, SiLU + sigmoid), linear 1x1 projection, identity shortcut when
shape allows. The B0 stage table below is the paper's Table 1; ``width``/``depth`` are its compound-scaling
multipliers (channels rounded to multiples of 8, repeats rounded up). Stochastic depth is left out: it is a
training regulariser, not part of the architecture, and our trainer has no per-block drop schedule.

Row: ``EfficientNet`` [width, taps, depth] returns the last block of each tapped stage (default: the stride
8/16/32 stage ends, 40/112/320 channels at width 1.0) for ``Index`` rows; it ignores the YOLO scale.
"""

import math

from torch import nn

from gnv2.models.conv import Conv
from gnv2.models.layers import SqueezeExcite, round_channels
from gnv2.models.registry import WholeBackbone, register

# EfficientNet-B0 (Table 1): expansion ratio, kernel, stride, output channels, repeats.
EFFICIENTNET_B0_STAGES = (
    (1, 3, 1, 16, 1),
    (6, 3, 2, 24, 2),
    (6, 5, 2, 40, 2),
    (6, 3, 2, 80, 3),
    (6, 5, 1, 112, 3),
    (6, 5, 2, 192, 4),
    (6, 3, 1, 320, 1),
)


class MBConv(nn.Module):
    """Inverted residual with SE: [1x1 expand] -> k x k depthwise (stride s) -> SE -> 1x1 project."""

    def __init__(self, c1, c2, k=3, s=1, expand=6, se_ratio=0.25):
        super().__init__()
        c_mid = c1 * expand
        self.expand = Conv(c1, c_mid, 1, act=nn.SiLU()) if expand != 1 else nn.Identity()
        self.dw = Conv(c_mid, c_mid, k, s, g=c_mid, act=nn.SiLU())
        self.se = SqueezeExcite(c_mid, max(1, int(c1 * se_ratio)), act=nn.SiLU, gate=nn.Sigmoid)
        self.project = Conv(c_mid, c2, 1, act=False)
        self.residual = s == 1 and c1 == c2

    def forward(self, x):
        y = self.project(self.se(self.dw(self.expand(x))))
        return x + y if self.residual else y


@register
class EfficientNet(WholeBackbone, nn.Module):
    """EfficientNet-B0-layout feature extractor (stem 3x3/2 32 ch, seven MBConv stages), tapped at ``taps``."""

    def __init__(self, width=1.0, taps=(2, 4, 6), depth=1.0):
        super().__init__()
        c_in = round_channels(32 * width, 8)
        self.stem = Conv(3, c_in, 3, 2, act=nn.SiLU())
        blocks, self.channels = [], []
        for expand, k, s, c, n in EFFICIENTNET_B0_STAGES[: max(taps) + 1]:
            c_out = round_channels(c * width, 8)
            stage = [MBConv(c_in if i == 0 else c_out, c_out, k, s if i == 0 else 1, expand)
                     for i in range(int(math.ceil(n * depth)))]
            blocks.append(nn.Sequential(*stage))
            self.channels.append(c_out)
            c_in = c_out
        self.blocks = nn.ModuleList(blocks)  # one per stage
        self.taps = tuple(taps)
