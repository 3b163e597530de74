"""Attention rows that keep the channel count: CBAM, ECA, EffectiveSE and BoTNet's MHSA.

- CBAM (Woo et al., "CBAM: Convolutional Block Attention Module", ECCV 2018): a channel gate from an MLP
  (reduction 16) shared by the average- and max-pooled map, then a spatial gate from a 7x7 conv over the
  channel-wise mean and max.
- ECA (Wang et al., "ECA-Net", CVPR 2020): a channel gate from a 1-D conv across the pooled channels, whose
  kernel size grows with log2 of the channel count, so no dimensionality reduction is needed.
- EffectiveSE (Lee & Park, "CenterMask", CVPR 2020): SE with one full-width 1x1 conv and a hard-sigmoid.
- MHSA (Srinivas et al., "Bottleneck Transformers", CVPR 2021): multi-head self-attention over all
  positions with 2-D relative position logits (query . (r_dy + r_dx)). BoTNet's tables are tied to one
  feature size; here relative distances are clipped to +-``max_dist`` (Shaw et al., 2018), so the same
  weights work at any input size and aspect ratio.

Global average pooling is an ``nn.AdaptiveAvgPool2d`` in every module (and in ``SqueezeExcite``), so the
thop GFLOPs count it the same way everywhere.
"""

import math

import torch
from torch import nn

from gnv2.models.registry import SameChannels, register


@register
class CBAM(SameChannels, nn.Module):
    """Channel gate then spatial gate, both sigmoids: output = x * Mc(x) * Ms(x * Mc(x))."""

    def __init__(self, c, reduction=16, k=7):
        super().__init__()
        c_mid = max(c // reduction, 1)
        self.avg = nn.AdaptiveAvgPool2d(1)
        self.mlp = nn.Sequential(nn.Conv2d(c, c_mid, 1, bias=False), nn.ReLU(), nn.Conv2d(c_mid, c, 1, bias=False))
        self.spatial = nn.Conv2d(2, 1, k, padding=k // 2, bias=False)

    def gated(self, x):
        """(channel gate (B, C, 1, 1), spatial gate (B, 1, H, W), x * channel gate).

        The shared MLP reads the average- and the max-pooled map side by side as one (B, C, 1, 2) map: one
        pass of its two 1x1 convs instead of two (same weights, same sums per position), and the channel-gated
        map is computed once for both the spatial gate and the output."""
        pooled = torch.cat((self.avg(x), x.amax(dim=(2, 3), keepdim=True)), 3)
        both = self.mlp(pooled)
        channel = (both[..., :1] + both[..., 1:]).sigmoid()  # two slices + Add: OpenCV DNN 4.5 has no ReduceSum
        y = x * channel
        pooled = torch.cat((y.mean(1, keepdim=True), y.amax(1, keepdim=True)), 1)
        return channel, self.spatial(pooled).sigmoid(), y

    def gates(self, x):
        """(channel gate (B, C, 1, 1), spatial gate (B, 1, H, W)), both in (0, 1)."""
        return self.gated(x)[:2]

    def forward(self, x):
        _, spatial, y = self.gated(x)
        return y * spatial


def eca_kernel_size(c, gamma=2, b=1):
    """ECA-Net's adaptive kernel: the odd number nearest above |log2(C) + b| / gamma."""
    t = int(abs((math.log2(c) + b) / gamma))
    return t if t % 2 else t + 1


@register
class ECA(SameChannels, nn.Module):
    """Efficient channel attention: pooled channels -> 1-D conv (kernel from C) -> sigmoid gate."""

    def __init__(self, c, gamma=2, b=1):
        super().__init__()
        self.k = eca_kernel_size(c, gamma, b)
        self.avg = nn.AdaptiveAvgPool2d(1)
        self.conv = nn.Conv1d(1, 1, self.k, padding=self.k // 2, bias=False)

    def gate(self, x):
        y = self.avg(x).flatten(2).transpose(1, 2)  # (B, 1, C): channels as a 1-D signal
        return self.conv(y).transpose(1, 2).unsqueeze(-1).sigmoid()

    def forward(self, x):
        return x * self.gate(x)


@register
class EffectiveSE(SameChannels, nn.Module):
    """eSE: one C->C 1x1 conv on the pooled map (no reduction, so no channel information is lost)."""

    def __init__(self, c):
        super().__init__()
        self.avg = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Conv2d(c, c, 1, bias=True)
        self.gate = nn.Hardsigmoid()

    def forward(self, x):
        return x * self.gate(self.fc(self.avg(x)))


def relative_index(n, max_dist, device):
    """(n, n) indices into a (2 * max_dist + 1)-row table: clip(j - i, -max_dist, max_dist) + max_dist."""
    pos = torch.arange(n, device=device)
    return (pos[None, :] - pos[:, None]).clamp(-max_dist, max_dist) + max_dist


@register
class MHSA(SameChannels, nn.Module):
    """BoTNet multi-head self-attention with clipped 2-D relative position logits, as a residual row.

    logits(p, p') = q_p . k_p' + q_p . (r_h[y' - y] + r_w[x' - x]), softmax over p', weighted sum of v.
    The row returns x + MHSA(x), like the residual BoT block it comes from, so it can start near identity.
    """

    def __init__(self, c, heads=4, max_dist=16):
        super().__init__()
        if c % heads:
            raise ValueError(f"MHSA: channels {c} not divisible by heads {heads}")
        self.heads, self.d, self.max_dist = heads, c // heads, max_dist
        self.qkv = nn.Conv2d(c, 3 * c, 1, bias=True)
        self.rel_h = nn.Parameter(torch.randn(2 * max_dist + 1, self.d) * self.d ** -0.5)
        self.rel_w = nn.Parameter(torch.randn(2 * max_dist + 1, self.d) * self.d ** -0.5)

    def position_logits(self, q, h, w):
        """(B, heads, HW, HW) content-position logits for queries q of shape (B, heads, H, W, d)."""
        r_h = self.rel_h[relative_index(h, self.max_dist, q.device)]  # (H, H', d)
        r_w = self.rel_w[relative_index(w, self.max_dist, q.device)]  # (W, W', d)
        lh = torch.einsum("bnyxd,yzd->bnyxz", q, r_h)
        lw = torch.einsum("bnyxd,xzd->bnyxz", q, r_w)
        b, n = q.shape[:2]
        return (lh.unsqueeze(-1) + lw.unsqueeze(-2)).reshape(b, n, h * w, h * w)

    def attend(self, x):
        b, c, h, w = x.shape
        q, k, v = self.qkv(x).reshape(b, 3, self.heads, self.d, h * w).unbind(1)  # each (B, n, d, HW)
        q = q * self.d ** -0.5
        content = q.transpose(-2, -1) @ k  # (B, n, HW, HW)
        position = self.position_logits(q.permute(0, 1, 3, 2).reshape(b, self.heads, h, w, self.d), h, w)
        attn = (content + position).softmax(-1)
        return (v @ attn.transpose(-2, -1)).reshape(b, c, h, w)

    def forward(self, x):
        return x + self.attend(x)
