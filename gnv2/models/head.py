"""The YOLOv8 anchor-free decoupled head (Detect), its distribution focal decoding (DFL) and the anchor
helpers the loss shares with it."""

import math

import torch
from torch import nn

from gnv2.models.conv import Conv
from gnv2.models.registry import register


def make_anchors(feats, strides, offset=0.5):
    """Grid-cell centres of every level, in level pixels, and the stride of each: ((A, 2), (A, 1))."""
    points, stride_col = [], []
    dtype, device = feats[0].dtype, feats[0].device
    for feat, stride in zip(feats, strides):
        h, w = feat.shape[2:]
        sx = torch.arange(w, device=device, dtype=dtype) + offset
        sy = torch.arange(h, device=device, dtype=dtype) + offset
        yy, xx = torch.meshgrid(sy, sx, indexing="ij")
        points.append(torch.stack((xx, yy), -1).view(-1, 2))
        stride_col.append(torch.full((h * w, 1), float(stride), dtype=dtype, device=device))
    return torch.cat(points), torch.cat(stride_col)


def dist2bbox(distance, anchor_points, xywh=True, dim=-1):
    """(left, top, right, bottom) distances from anchor points to boxes, as xywh or xyxy."""
    lt, rb = distance.chunk(2, dim)
    x1y1 = anchor_points - lt
    x2y2 = anchor_points + rb
    if xywh:
        return torch.cat(((x1y1 + x2y2) / 2, x2y2 - x1y1), dim)
    return torch.cat((x1y1, x2y2), dim)


def bbox2dist(anchor_points, bbox, reg_max):
    """Inverse of dist2bbox for xyxy boxes, clamped into the DFL's range [0, reg_max - 0.01]."""
    x1y1, x2y2 = bbox.chunk(2, -1)
    return torch.cat((anchor_points - x1y1, x2y2 - anchor_points), -1).clamp_(0, reg_max - 0.01)


class DFL(nn.Module):
    """Distribution focal loss decoding: expected value of a softmax over ``reg_max`` bins per side.

    Kept as a frozen 1x1 conv with weights 0..reg_max-1 so it exports as one op and counts as YOLOv8's does.
    """

    def __init__(self, c1=16):
        super().__init__()
        self.conv = nn.Conv2d(c1, 1, 1, bias=False).requires_grad_(False)
        self.conv.weight.data[:] = torch.arange(c1, dtype=torch.float).view(1, c1, 1, 1)
        self.c1 = c1

    def forward(self, x):
        b, _, a = x.shape
        return self.conv(x.view(b, 4, self.c1, a).transpose(2, 1).softmax(1)).view(b, 4, a)


@register
class Detect(nn.Module):
    """YOLOv8 head: per level a box branch (4 x reg_max logits) and a class branch (nc logits).

    Train mode returns the raw per-level maps; eval mode the decoded (B, 4 + nc, A) tensor with xywh boxes
    in input pixels and sigmoid class scores.
    """

    end2end = False

    def __init__(self, nc=80, ch=()):
        super().__init__()
        self.nc = nc
        self.nl = len(ch)
        self.reg_max = 16
        self.no = nc + self.reg_max * 4
        self.register_buffer("stride", torch.zeros(self.nl), persistent=False)
        c2 = max(16, ch[0] // 4, self.reg_max * 4)
        c3 = max(ch[0], min(nc, 100))
        self.cv2 = nn.ModuleList(self.box_branch(x, c2) for x in ch)
        self.cv3 = nn.ModuleList(self.cls_branch(x, c3) for x in ch)
        self.dfl = DFL(self.reg_max)

    @classmethod
    def from_row(cls, ch, args, n, scale):
        nc, *rest = args
        return cls(nc, list(ch), *rest), None

    def box_branch(self, c_in, c_mid):
        return nn.Sequential(Conv(c_in, c_mid, 3), Conv(c_mid, c_mid, 3), nn.Conv2d(c_mid, 4 * self.reg_max, 1))

    def cls_branch(self, c_in, c_mid):
        return nn.Sequential(Conv(c_in, c_mid, 3), Conv(c_mid, c_mid, 3), nn.Conv2d(c_mid, self.nc, 1))

    def forward(self, x):
        if self.training:
            return self.forward_maps(x, self.cv2, self.cv3)
        return self.decode_branches(x, self.cv2, self.cv3)

    def forward_maps(self, x, box_branches, cls_branches):
        return [torch.cat((box(xi), cls(xi)), 1) for xi, box, cls in zip(x, box_branches, cls_branches)]

    def decode_branches(self, x, box_branches, cls_branches):
        """The decoded output of these branches on the neck maps ``x`` (``decode_parts``)."""
        return self.decode_parts([box(xi) for xi, box in zip(x, box_branches)],
                                 [cls(xi) for xi, cls in zip(x, cls_branches)])

    def decode(self, maps):
        """The (B, 4 + nc, A) output from ``forward_maps``' per-level maps (box logits, then class logits)."""
        parts = [m.split((self.reg_max * 4, self.nc), 1) for m in maps]
        return self.decode_parts([box for box, _ in parts], [cls for _, cls in parts])

    def decode_parts(self, box_maps, cls_maps):
        """The (B, 4 + nc, A) output from the per-level box and class maps apart. The eval forward (and so every
        export) takes this route: each kind is flattened and joined over the levels on its own, with no
        per-level concat to split again. The values are the same; OpenVINO ran the concat-then-split form's
        joins and their layout changes in FP32 around INT8 convs (YOLOv8s at 320: 0.15-0.25 ms of 8.5)."""
        b = box_maps[0].shape[0]
        box = torch.cat([m.view(b, self.reg_max * 4, -1) for m in box_maps], 2)
        cls = torch.cat([m.view(b, self.nc, -1) for m in cls_maps], 2)
        anchors, strides = make_anchors(box_maps, self.stride, 0.5)
        xywh = dist2bbox(self.dfl(box), anchors.T.unsqueeze(0), xywh=True, dim=1) * strides.T
        return torch.cat((xywh, cls.sigmoid()), 1)

    def bias_init(self):
        self.init_branch_biases(self.cv2, self.cv3)

    def init_branch_biases(self, box_branches, cls_branches):
        """YOLOv8 prior: box logits at 1, class logits at ~5 objects per 640x640 image per level."""
        for box, cls, s in zip(box_branches, cls_branches, self.stride.tolist()):
            box[-1].bias.data[:] = 1.0
            cls[-1].bias.data[: self.nc] = math.log(5 / self.nc / (640 / s) ** 2)
