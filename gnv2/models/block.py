"""YOLOv5/YOLOv8 blocks: Bottleneck, C3 (CSP with 3 convs), C2f (CSP with 2 convs and every split kept)
and SPPF (fast spatial pyramid pooling)."""

import torch
from torch import nn

from gnv2.models.conv import Conv
from gnv2.models.registry import RepeatedBlock, ScaledOut, register


class Bottleneck(nn.Module):
    """Two convs with an optional residual (only when input and output widths agree)."""

    def __init__(self, c1, c2, shortcut=True, g=1, k=(3, 3), e=0.5):
        super().__init__()
        c_ = int(c2 * e)
        self.cv1 = Conv(c1, c_, k[0], 1)
        self.cv2 = Conv(c_, c2, k[1], 1, g=g)
        self.add = shortcut and c1 == c2

    def forward(self, x):
        y = self.cv2(self.cv1(x))
        return x + y if self.add else y


@register
class C3(RepeatedBlock, nn.Module):
    """CSP bottleneck with three convs (YOLOv5): one path through n bottlenecks, one straight."""

    def __init__(self, c1, c2, n=1, shortcut=True, g=1, e=0.5):
        super().__init__()
        c_ = int(c2 * e)
        self.cv1 = Conv(c1, c_, 1, 1)
        self.cv2 = Conv(c1, c_, 1, 1)
        self.cv3 = Conv(2 * c_, c2, 1)
        self.m = nn.Sequential(*(Bottleneck(c_, c_, shortcut, g, k=(1, 3), e=1.0) for _ in range(n)))

    def forward(self, x):
        return self.cv3(torch.cat((self.m(self.cv1(x)), self.cv2(x)), 1))


@register
class C2f(RepeatedBlock, nn.Module):
    """CSP bottleneck with two convs (YOLOv8): the output of every bottleneck joins the final 1x1 conv.

    Subclasses swap the inner block through ``make_block`` (GhostNetV2 bottlenecks, CIB, ...).
    """

    def __init__(self, c1, c2, n=1, shortcut=False, g=1, e=0.5):
        super().__init__()
        self.c = int(c2 * e)
        self.cv1 = Conv(c1, 2 * self.c, 1, 1)
        self.cv2 = Conv((2 + n) * self.c, c2, 1)
        self.m = nn.ModuleList(self.make_block(self.c, shortcut, g) for _ in range(n))
        self.split = None  # (straight, into the blocks) widths of cv1's output once pruned (gnv2.prune)

    def make_block(self, c, shortcut, g):
        return Bottleneck(c, c, shortcut, g, k=(3, 3), e=1.0)

    def forward(self, x):
        y = list(self.cv1(x).split(self.split or (self.c, self.c), 1))  # split: a pruned model's halves
        for m in self.m:
            y.append(m(y[-1]))
        return self.cv2(torch.cat(y, 1))


@register
class SPPF(ScaledOut, nn.Module):
    """Spatial pyramid pooling, fast: three chained k x k max-pools instead of parallel 5/9/13 pools."""

    def __init__(self, c1, c2, k=5):
        super().__init__()
        c_ = c1 // 2
        self.cv1 = Conv(c1, c_, 1, 1)
        self.cv2 = Conv(c_ * 4, c2, 1, 1)
        self.m = nn.MaxPool2d(kernel_size=k, stride=1, padding=k // 2)

    def forward(self, x):
        y = [self.cv1(x)]
        for _ in range(3):
            y.append(self.m(y[-1]))
        return self.cv2(torch.cat(y, 1))
