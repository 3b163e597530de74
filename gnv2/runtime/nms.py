"""From the eval-mode head output (B, 4+nc, A) to per-image detections [x1, y1, x2, y2, score, cls].

Two decoders share one output format so that validation, export parity checks and the deploy runtime
never care which head produced the boxes: class-wise NMS (``torchvision.ops.batched_nms``) for the
one-to-many heads, and a plain top-k for YOLOv10's one-to-one head, which was trained to emit a
single box per object and needs no suppression. Exports with the NMS in their graph emit (N, 7) rows
for the whole batch instead; ``split_by_image`` brings those to the same per-image form.
"""

import numpy as np
import torch
from torchvision.ops import batched_nms

from gnv2.utils.boxes import xywh2xyxy


def postprocess(
    preds,
    conf,
    iou,
    max_det,
    multi_label=False,
    end2end=False,
    classes=None,
    agnostic=False,
    max_nms=30000,
):
    """Decode a batch of raw predictions into a list of (N, 6) float tensors, one per image.

    ``preds`` holds centre-size boxes in input pixels and sigmoid class scores. Candidates need a score
    strictly above ``conf``. ``multi_label`` makes every (box, class) pair above ``conf`` a candidate,
    as validation does to recover recall; otherwise each box keeps its best class only. At most
    ``max_nms`` candidates (the highest scoring) enter NMS, at most ``max_det`` leave it, sorted by
    score. ``classes`` keeps only those class indices; ``agnostic`` suppresses across classes.
    ``end2end`` (YOLOv10 one-to-one output) skips NMS and keeps the ``max_det`` best (anchor, class)
    pairs above ``conf``.
    """
    preds = _as_tensor(preds)
    boxes = xywh2xyxy(preds[:, :4].transpose(1, 2))  # (B, A, 4)
    scores = preds[:, 4:].transpose(1, 2)  # (B, A, nc)
    if classes is not None:
        scores = scores * _class_mask(classes, scores.shape[-1], scores.device).to(scores.dtype)
    if end2end:
        return [_topk_pairs(b, s, conf, max_det) for b, s in zip(boxes, scores)]
    select = _all_labels if multi_label else _best_label
    out = []
    for b, s in zip(boxes, scores):
        b, score, cls = select(b, s, conf)
        out.append(_nms(b, score, cls, iou, max_det, agnostic, max_nms))
    return out


def _as_tensor(preds):
    """Accept the torch model's tensor or an ONNX runner's ndarray; refuse anything else loudly."""
    if isinstance(preds, np.ndarray):
        preds = torch.from_numpy(preds)
    if not isinstance(preds, torch.Tensor):
        raise TypeError(f"postprocess expects a (B, 4+nc, A) tensor, got {type(preds).__name__}")
    if preds.ndim != 3 or preds.shape[1] < 5:
        raise ValueError(f"postprocess expects shape (B, 4+nc, A) with nc >= 1, got {tuple(preds.shape)}")
    return preds if preds.dtype in (torch.float32, torch.float64) else preds.float()  # NMS wants full precision


def _class_mask(classes, nc, device):
    """(nc,) mask of the classes to keep; zeroing the others' scores keeps them below any ``conf``."""
    mask = torch.zeros(nc, dtype=torch.bool, device=device)
    mask[torch.as_tensor(list(classes), dtype=torch.long, device=device)] = True
    return mask


def _best_label(boxes, scores, conf):
    """One candidate per box: its highest class score."""
    score, cls = scores.max(1)
    keep = score > conf
    return boxes[keep], score[keep], cls[keep]


def _all_labels(boxes, scores, conf):
    """One candidate per (box, class) pair above ``conf``."""
    i, j = (scores > conf).nonzero(as_tuple=True)
    return boxes[i], scores[i, j], j


def _nms(boxes, score, cls, iou, max_det, agnostic, max_nms):
    """Cap the candidates, suppress overlaps within each class (or across all), keep the best ``max_det``."""
    if score.numel() > max_nms:
        top = score.topk(max_nms).indices
        boxes, score, cls = boxes[top], score[top], cls[top]
    groups = torch.zeros_like(cls) if agnostic else cls
    keep = batched_nms(boxes, score, groups, iou)[:max_det]  # sorted by decreasing score
    return _pack(boxes[keep], score[keep], cls[keep])


def _topk_pairs(boxes, scores, conf, max_det):
    """The ``max_det`` highest (anchor, class) scores above ``conf``; a box may appear once per class."""
    nc = scores.shape[-1]
    flat = scores.reshape(-1)
    top = flat.topk(min(max_det, flat.numel()))
    keep = top.values > conf
    idx = top.indices[keep]
    return _pack(boxes[idx // nc], top.values[keep], idx % nc)


def _pack(boxes, score, cls):
    return torch.cat([boxes, score[:, None], cls[:, None].to(boxes.dtype)], 1)


def split_by_image(dets, batch):
    """(N, 7) in-graph detections -> list of ``batch`` (n_i, 6) arrays [x1, y1, x2, y2, score, cls]."""
    image = dets[:, 0].astype(int) if len(dets) else dets[:, 0]
    return [dets[image == i, 1:] for i in range(batch)]
