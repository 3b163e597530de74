"""YOLOv10 (Wang et al., "YOLOv10: Real-Time End-to-End Object Detection", 2024) modules.

- RepVGGDW: a 7x7 depthwise conv trained with a parallel 3x3 depthwise branch, merged into one 7x7 by fuse().
- CIB / C2fCIB: the compact inverted block (depthwise 3x3, pointwise, [large-kernel] depthwise, pointwise,
  depthwise) inside a C2f.
- Attention / PSA: partial self-attention -- half of the channels go through multi-head attention and an FFN.
- v10Detect: the YOLOv8 head with a lighter (depthwise-separable) class branch and a second, one-to-one set of
  branches trained with one-to-one assignment, so inference needs no NMS.

On v10Detect's cost: the reference computes both branches in eval mode (using only the one-to-one output), and
its published 8.7 / 25.1 GFLOPs (n / s) are thop counts of that graph. We keep that for the unfused eval
model, so ``gnv2 profile`` matches the published figures, and make ``fuse()`` -- the deploy form that export
uses -- drop the one-to-many branch, as the reference's fuse does. ``head.eval_one2many = False`` skips the
unused branch in an unfused eval model too (faster validation); outputs are identical either way.

Which branch decodes is the model's ``end2end`` (True for gnv2's own YOLOv10 models, as the paper's): a
checkpoint of the reference saved with ``end2end: False`` (its 8.4 releases) is decoded by the reference from
the one-to-many branch plus NMS, so ``gnv2 convert`` records the flag in the model config and
``set_end2end(False)`` makes the eval output (and ``fuse()``) the one-to-many branch's; every decoder reads
``model.end2end`` to pick top-k or NMS.
"""

import copy

import torch
from torch import nn

from gnv2.models.block import C2f
from gnv2.models.conv import Conv
from gnv2.models.head import Detect
from gnv2.models.registry import ScaledOut, register


class RepVGGDW(nn.Module):
    """SiLU(dw7x7(x) + dw3x3(x)), re-parameterised into a single 7x7 depthwise conv by fuse()."""

    def __init__(self, c):
        super().__init__()
        self.conv = Conv(c, c, 7, 1, 3, g=c, act=False)
        self.conv1 = Conv(c, c, 3, 1, 1, g=c, act=False)
        self.act = nn.SiLU()

    def forward(self, x):
        y = self.conv(x)
        if self.conv1 is not None:
            y = y + self.conv1(x)
        return self.act(y)

    def fuse(self):
        if self.conv1 is None:
            return self
        big, small = self.conv.fuse().conv, self.conv1.fuse().conv
        big.weight.data += nn.functional.pad(small.weight.data, [2, 2, 2, 2])
        big.bias.data += small.bias.data
        self.conv1 = None
        return self


class CIB(nn.Module):
    """Compact inverted block: dw3x3 -> 1x1 (2c_) -> dw3x3 or RepVGGDW -> 1x1 -> dw3x3, residual if c1 == c2."""

    def __init__(self, c1, c2, shortcut=True, e=0.5, lk=False):
        super().__init__()
        c_ = int(c2 * e)
        self.cv1 = nn.Sequential(
            Conv(c1, c1, 3, g=c1),
            Conv(c1, 2 * c_, 1),
            RepVGGDW(2 * c_) if lk else Conv(2 * c_, 2 * c_, 3, g=2 * c_),
            Conv(2 * c_, c2, 1),
            Conv(c2, c2, 3, g=c2),
        )
        self.add = shortcut and c1 == c2

    def forward(self, x):
        y = self.cv1(x)
        return x + y if self.add else y


@register
class C2fCIB(C2f):
    """C2f with CIB inner blocks; row args [c2, shortcut, lk] (lk: large-kernel RepVGGDW in the CIB)."""

    def __init__(self, c1, c2, n=1, shortcut=False, lk=False, g=1, e=0.5):
        self.lk = lk  # read by make_block while C2f builds the blocks
        super().__init__(c1, c2, n, shortcut, g, e)

    def make_block(self, c, shortcut, g):
        return CIB(c, c, shortcut, e=1.0, lk=self.lk)


class Attention(nn.Module):
    """Multi-head self-attention on a conv map (keys at half the head width) plus a depthwise position term."""

    def __init__(self, dim, num_heads=8, attn_ratio=0.5):
        super().__init__()
        self.num_heads = num_heads
        self.head_dim = dim // num_heads
        self.key_dim = int(self.head_dim * attn_ratio)
        self.scale = self.key_dim ** -0.5
        self.qkv = Conv(dim, dim + 2 * self.key_dim * num_heads, 1, act=False)
        self.proj = Conv(dim, dim, 1, act=False)
        self.pe = Conv(dim, dim, 3, 1, g=dim, act=False)

    def forward(self, x):
        b, c, h, w = x.shape
        qkv = self.qkv(x).view(b, self.num_heads, 2 * self.key_dim + self.head_dim, h * w)
        q, k, v = qkv.split((self.key_dim, self.key_dim, self.head_dim), 2)
        attn = ((q.transpose(-2, -1) @ k) * self.scale).softmax(-1)
        y = (v @ attn.transpose(-2, -1)).view(b, c, h, w) + self.pe(v.reshape(b, c, h, w))
        return self.proj(y)


@register
class PSA(ScaledOut, nn.Module):
    """Partial self-attention: split channels in two, attention + FFN on one half, 1x1 conv over both."""

    def __init__(self, c1, c2, e=0.5):
        super().__init__()
        if c1 != c2:
            raise ValueError(f"PSA keeps the channel count; got {c1} -> {c2}")
        self.c = int(c1 * e)
        self.cv1 = Conv(c1, 2 * self.c, 1, 1)
        self.cv2 = Conv(2 * self.c, c1, 1)
        self.attn = Attention(self.c, attn_ratio=0.5, num_heads=max(self.c // 64, 1))
        self.ffn = nn.Sequential(Conv(self.c, self.c * 2, 1), Conv(self.c * 2, self.c, 1, act=False))

    def forward(self, x):
        a, b = self.cv1(x).split((self.c, self.c), 1)
        b = b + self.attn(b)
        b = b + self.ffn(b)
        return self.cv2(torch.cat((a, b), 1))


@register
class v10Detect(Detect):  # noqa: N801 (the name users know from YOLOv10 configs)
    """YOLOv10 dual-assignment head. Train: {"one2many": maps, "one2one": maps}; eval: one-to-one decoded."""

    end2end = True
    eval_one2many = True
    detach_one2one = True  # the reference's: the one-to-one loss trains its branch only (train setting o2o_detach)

    def __init__(self, nc=80, ch=()):
        super().__init__(nc, ch)
        self.one2one_cv2 = copy.deepcopy(self.cv2)
        self.one2one_cv3 = copy.deepcopy(self.cv3)

    def cls_branch(self, c_in, c_mid):
        return nn.Sequential(
            nn.Sequential(Conv(c_in, c_in, 3, g=c_in), Conv(c_in, c_mid, 1)),
            nn.Sequential(Conv(c_mid, c_mid, 3, g=c_mid), Conv(c_mid, c_mid, 1)),
            nn.Conv2d(c_mid, self.nc, 1),
        )

    def set_end2end(self, flag):
        """Decode with the one-to-one branch (top-k, no NMS) when ``flag``, else with the one-to-many one (NMS)."""
        if not isinstance(flag, bool):
            raise ValueError(f"end2end must be true or false, got {flag!r}")
        self.end2end = flag

    def forward(self, x):
        if not self.training and not self.end2end:  # a reference checkpoint's one-to-many decoding (docstring)
            if self.cv2 is None:
                raise RuntimeError("this v10Detect was fused for one-to-one decoding; end2end=False needs the "
                                   "one-to-many branch")
            return self.decode_branches(x, self.cv2, self.cv3)
        # detached (the reference's), the one-to-one branch's gradients do not steer the shared neck
        x_one2one = [xi.detach() for xi in x] if self.detach_one2one else x
        if self.training:
            if self.cv2 is None:
                raise RuntimeError("this v10Detect was fused (one-to-many branch dropped); train an unfused model")
            # the one-to-one maps first: the backward then sums the neck gradients in the order earlier runs did
            one2one = self.forward_maps(x_one2one, self.one2one_cv2, self.one2one_cv3)
            return {"one2many": self.forward_maps(x, self.cv2, self.cv3), "one2one": one2one}
        if self.eval_one2many and self.cv2 is not None:
            self.forward_maps(x, self.cv2, self.cv3)  # the reference's eval graph (see module docstring)
        return self.decode_branches(x_one2one, self.one2one_cv2, self.one2one_cv3)

    def bias_init(self):
        """Detect's prior on both branch sets."""
        super().bias_init()
        self.init_branch_biases(self.one2one_cv2, self.one2one_cv3)

    def fuse(self):
        """Deploy form: only the branch that decodes is kept (one-to-one unless ``end2end`` is False)."""
        if self.end2end:
            self.cv2 = self.cv3 = None
        else:
            self.one2one_cv2 = self.one2one_cv3 = None
        return self
