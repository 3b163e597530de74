"""``--format onnx-opencv``: an ONNX graph that OpenCV's DNN module loads, down to the 4.5/4.6 that
Debian 12 and Ubuntu 22.04/24.04 ship (and current 4.x/5.x).

The plain export holds two things those importers refuse: the DFL decode (a 3-D reshape, a transpose
and a softmax over the bins of a (B, 4, 16, A) view: "Reshape ... Assertion failed" in 4.6) and
YOLOv10's attention, whose Split by unequal sizes given as an input (opset >= 13) the 4.5/4.6 Split
parser cannot read (and, once that is rewritten, a Mul after a two-input MatMul, which 4.5/4.6 fold
into the MatMul wrongly). Here both are re-expressed with ops those versions have run for years: per-level
4-D maps, channel slices, softmax over axis 1, a grouped 1x1 convolution for the DFL expectation,
elementwise maths with constant anchor maps, and one 2-D matmul pair per attention head. The maths
and the output are the plain export's ((B, 4 + nc, A): xywh in input pixels, sigmoid scores, levels
in order, anchors row-major), so every gnv2 runtime reads the file as it reads any raw export.

A C++ program cannot read ONNX metadata through cv::dnn, so a ``<file>.json`` sidecar carries what
the SLAM example needs (class names, input size, whether the head is one-to-one) in the subset of
JSON that ``cv::FileStorage`` parses (no null).
"""

import copy
import json
from pathlib import Path

import torch
from torch import nn

from gnv2.models.head import make_anchors
from gnv2.models.yolov10 import Attention
from gnv2.utils.errors import UserError
from gnv2.utils.fileio import atomic_write_text

FORMAT = "onnx-opencv"


class OpenCVDecode(nn.Module):
    """The head's branches and its decode, written per level in 4-D tensors (same maths as Detect.decode)."""

    def __init__(self, head):
        super().__init__()
        self.inner = head
        self.f, self.i = head.f, head.i  # DetectionModel.forward routes inputs by these
        r = head.reg_max
        self.register_buffer("bins", torch.arange(r, dtype=torch.float32).view(1, r, 1, 1).repeat(4, 1, 1, 1))

    def forward(self, x):
        h = self.inner
        one2one = bool(getattr(h, "end2end", False))
        maps = h.forward_maps(x, h.one2one_cv2, h.one2one_cv3) if one2one else h.forward_maps(x, h.cv2, h.cv3)
        anchors, _ = make_anchors(maps, h.stride, 0.5)
        out, start = [], 0
        for m, stride in zip(maps, h.stride.tolist()):
            b, _, rows, cols = m.shape
            grid = anchors[start:start + rows * cols].T.reshape(1, 2, rows, cols)
            start += rows * cols
            xywh = self.boxes(m[:, :4 * h.reg_max], grid, stride)
            scores = m[:, 4 * h.reg_max:].sigmoid()
            out.append(torch.cat((xywh, scores), 1).reshape(b, 4 + h.nc, rows * cols))
        return torch.cat(out, 2)

    def boxes(self, logits, grid, stride):
        """(B, 4*reg_max, H, W) side-bin logits -> (B, 4, H, W) xywh in input pixels, as dist2bbox does."""
        r = self.inner.reg_max
        probs = torch.cat([logits[:, k * r:(k + 1) * r].softmax(1) for k in range(4)], 1)
        dist = nn.functional.conv2d(probs, self.bins, groups=4)  # expected bin per side: (l, t, r, b)
        x1y1 = grid - dist[:, :2]
        x2y2 = grid + dist[:, 2:]
        return torch.cat(((x1y1 + x2y2) / 2, x2y2 - x1y1), 1) * stride


class OpenCVAttention(nn.Module):
    """YOLOv10's Attention with heads cut by channel slices and 2-D matmuls (same maths, no unequal Split)."""

    def __init__(self, attn):
        super().__init__()
        self.inner = attn

    def forward(self, x):
        a = self.inner
        b, c, h, w = x.shape
        n, kd, hd = h * w, a.key_dim, a.head_dim
        qkv = a.qkv(x)  # channels per head: [q (kd), k (kd), v (hd)]
        ys, vs = [], []
        for i in range(a.num_heads):
            o = i * (2 * kd + hd)
            q = qkv[:, o:o + kd].reshape(b, kd, n)
            k = qkv[:, o + kd:o + 2 * kd].reshape(b, kd, n)
            v = qkv[:, o + 2 * kd:o + 2 * kd + hd]
            # scale q, not q^T k: OpenCV 4.5/4.6 fold a Mul after a two-input MatMul into it wrongly
            attn = ((q * a.scale).transpose(1, 2) @ k).softmax(-1)  # (b, n, n)
            ys.append(v.reshape(b, hd, n) @ attn.transpose(1, 2))
            vs.append(v)
        y = torch.cat(ys, 1).reshape(b, c, h, w) + a.pe(torch.cat(vs, 1))
        return a.proj(y)


def swap_attention(module):
    """Replace every YOLOv10 Attention under ``module`` by its OpenCV form (in place)."""
    for name, child in module.named_children():
        if isinstance(child, Attention):
            setattr(module, name, OpenCVAttention(child))
        else:
            swap_attention(child)


def opencv_model(model, nms=False, dynamic=False, batch=1):
    """A copy of ``model`` whose graph OpenCV 4.5+ can import; the caller's model is untouched.

    Refuses what OpenCV's DNN cannot run: in-graph NMS (no NonMaxSuppression layer; the example runs
    cv::dnn::NMSBoxes), dynamic shapes (the anchor maps are constants of the export size) and batches
    (4.6 fails on the per-level reshape of a batch of 2; a SLAM front end sends one frame at a time).
    """
    if int(batch) != 1:
        raise UserError(f"--format {FORMAT} with --batch {batch}: OpenCV 4.5/4.6 run these graphs at batch 1 "
                        f"only; export with --batch 1")
    if nms:
        raise UserError(f"--format {FORMAT} with --nms: OpenCV's DNN has no NonMaxSuppression layer; export "
                        f"without --nms (examples/slam_frontend runs NMS itself)")
    if dynamic:
        raise UserError(f"--format {FORMAT} with --dynamic: OpenCV 4.5/4.6 need static shapes; export at the "
                        f"--imgsz you will run")
    model = copy.deepcopy(model)
    swap_attention(model)
    model.layers[-1] = OpenCVDecode(model.layers[-1])
    return model


def sidecar_path(onnx_path):
    return Path(str(onnx_path) + ".json")


def write_opencv_sidecar(onnx_path, meta):
    """``<file>.json`` with the metadata the C++ example reads through cv::FileStorage (ints, strings, lists)."""
    side = {"model_name": str(meta["model_name"]), "names": [str(n) for n in meta["names"]],
            "imgsz": int(meta["imgsz"][0]), "end2end": int(bool(meta.get("end2end"))),
            "stride": [int(s) for s in meta["stride"]], "format": FORMAT}
    atomic_write_text(sidecar_path(onnx_path), json.dumps(side, indent=2) + "\n")
    return sidecar_path(onnx_path)


def write_opencv(fp32, out, meta):
    """The table's onnx-opencv writer: the graph is traced straight to ``out``; this adds its C++ sidecar."""
    return write_opencv_sidecar(out, meta)
