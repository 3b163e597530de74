"""YOLOv8 detection loss (CIoU + DFL + BCE over task-aligned targets) and the YOLOv10 dual loss.

``loss(preds, targets) -> (total, parts)``: ``total`` is the per-image loss summed over the batch (so
the gradient scale matches the YOLOv8 recipe that lr0=0.01 and the nominal batch 64 were tuned for);
``parts`` is the detached per-image (box, cls, dfl) for logging.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F

from gnv2.models.head import bbox2dist, dist2bbox, make_anchors
from gnv2.train.assigner import task_aligned_assign
from gnv2.train.iou import ciou


def pad_targets(targets: torch.Tensor, batch_size: int):
    """(M, 6) rows [image, class, x1, y1, x2, y2] -> labels (B, K), boxes (B, K, 4), mask (B, K).

    K is the largest object count in one image; done with a sort and a scatter, not a loop per image.
    """
    device = targets.device
    if targets.shape[0] == 0:
        return (
            torch.zeros(batch_size, 0, dtype=torch.long, device=device),
            torch.zeros(batch_size, 0, 4, device=device),
            torch.zeros(batch_size, 0, dtype=torch.bool, device=device),
        )
    image = targets[:, 0].long()
    order = torch.argsort(image, stable=True)
    image, rows = image[order], targets[order]
    counts = torch.bincount(image, minlength=batch_size)
    starts = torch.cumsum(counts, 0) - counts
    slot = torch.arange(len(image), device=device) - starts[image]
    k = int(counts.max())
    labels = torch.zeros(batch_size, k, dtype=torch.long, device=device)
    boxes = torch.zeros(batch_size, k, 4, dtype=targets.dtype, device=device)
    mask = torch.zeros(batch_size, k, dtype=torch.bool, device=device)
    labels[image, slot] = rows[:, 1].long()
    boxes[image, slot] = rows[:, 2:6]
    mask[image, slot] = True
    return labels, boxes, mask


def distribution_focal_loss(pred_dist: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """DFL (Li et al., 2020): cross-entropy on the two bins around a continuous target, linearly weighted.

    pred_dist (N, 4, R) logits, target (N, 4) in [0, R-1) -> (N, 1).
    """
    left = target.long()
    right = left + 1
    weight_left = right - target
    weight_right = 1 - weight_left
    bins = pred_dist.shape[-1]
    flat = pred_dist.reshape(-1, bins)
    ce_left = F.cross_entropy(flat, left.view(-1), reduction="none").view(left.shape)
    ce_right = F.cross_entropy(flat, right.view(-1), reduction="none").view(left.shape)
    return (ce_left * weight_left + ce_right * weight_right).mean(-1, keepdim=True)


class DetectionLoss(nn.Module):
    """v8 loss for one head output (a list of per-level maps (B, 4*reg_max + nc, H, W))."""

    def __init__(self, nc, stride, reg_max=16, *, box, cls, dfl, topk, alpha, beta):
        super().__init__()
        self.nc, self.reg_max = nc, reg_max
        self.gains = (box, cls, dfl)
        self.topk, self.alpha, self.beta = topk, alpha, beta
        self.register_buffer("stride", torch.as_tensor(stride, dtype=torch.float32), persistent=False)
        self.register_buffer("proj", torch.arange(reg_max, dtype=torch.float32), persistent=False)

    def decode(self, anchor_points, pred_dist):
        """(B, A, 4*reg_max) bin logits -> (B, A, 4) xyxy in grid units (expected value of each side)."""
        b, a, _ = pred_dist.shape
        dist = pred_dist.view(b, a, 4, self.reg_max).softmax(3) @ self.proj.to(pred_dist.dtype)
        return dist2bbox(dist, anchor_points, xywh=False, dim=-1)

    def forward(self, feats, targets):
        bs = feats[0].shape[0]
        no = self.nc + 4 * self.reg_max
        flat = torch.cat([f.float().reshape(bs, no, -1) for f in feats], 2).permute(0, 2, 1)
        pred_dist, pred_logits = flat.split((4 * self.reg_max, self.nc), -1)
        anchor_points, stride_t = make_anchors(feats, self.stride, 0.5)
        anchor_points, stride_t = anchor_points.float(), stride_t.float()

        gt_labels, gt_bboxes, mask_gt = pad_targets(targets.to(flat.device, torch.float32), bs)
        pred_bboxes = self.decode(anchor_points, pred_dist)
        assigned = task_aligned_assign(
            pred_logits.detach().sigmoid(),
            pred_bboxes.detach() * stride_t,
            anchor_points * stride_t,
            gt_labels,
            gt_bboxes,
            mask_gt,
            topk=self.topk,
            alpha=self.alpha,
            beta=self.beta,
        )
        score_sum = assigned.scores.sum().clamp(min=1)
        loss_cls = F.binary_cross_entropy_with_logits(pred_logits, assigned.scores, reduction="sum") / score_sum
        loss_box, loss_dfl = self._box_losses(pred_dist, pred_bboxes, anchor_points, stride_t, assigned, score_sum)

        box_gain, cls_gain, dfl_gain = self.gains
        parts = torch.stack((loss_box * box_gain, loss_cls * cls_gain, loss_dfl * dfl_gain))
        return parts.sum() * bs, parts.detach()

    def _box_losses(self, pred_dist, pred_bboxes, anchor_points, stride_t, assigned, score_sum):
        """CIoU and DFL on foreground anchors, each weighted by the anchor's target score."""
        fg = assigned.fg_mask
        target_bboxes = assigned.bboxes / stride_t
        weight = assigned.scores.sum(-1)[fg].unsqueeze(-1)
        iou = ciou(pred_bboxes[fg], target_bboxes[fg]).unsqueeze(-1)
        loss_box = ((1.0 - iou) * weight).sum() / score_sum
        target_dist = bbox2dist(anchor_points, target_bboxes, self.reg_max - 1)  # inside the DFL's bins
        pred_fg = pred_dist[fg].view(-1, 4, self.reg_max)
        loss_dfl = (distribution_focal_loss(pred_fg, target_dist[fg]) * weight).sum() / score_sum
        return loss_box, loss_dfl


class DualAssignmentLoss(nn.Module):
    """YOLOv10 consistent dual assignment: one-to-many (top-k 10) + one-to-one (top-k 1) branches.

    The one-to-one branch learns to put a single high score on each object, so its output needs no NMS.
    With ``o2o_anneal`` > 0 its assigner starts at the one-to-many top-k and falls to 1 over that fraction
    of the epochs (``set_epoch``): on a short run a top-1 target from the first step gives the branch too
    few positives to learn from, and it ends emitting duplicates (see the README's YOLOv10 note).
    """

    def __init__(self, nc, stride, reg_max=16, *, topk, o2o_anneal=0.0, **kw):
        super().__init__()
        self.one2many = DetectionLoss(nc, stride, reg_max, topk=topk, **kw)
        self.one2one = DetectionLoss(nc, stride, reg_max, topk=1, **kw)
        self.topk, self.o2o_anneal = topk, float(o2o_anneal)

    def set_epoch(self, epoch: int, epochs: int) -> int:
        """The one-to-one top-k for ``epoch``: ``topk`` at epoch 0 down to 1 by ``o2o_anneal * epochs``."""
        span = self.o2o_anneal * epochs
        k = 1 if span <= 0 else max(1, round(self.topk - (self.topk - 1) * min(1.0, epoch / span)))
        self.one2one.topk = k
        return k

    def forward(self, preds, targets):
        total_many, parts_many = self.one2many(preds["one2many"], targets)
        total_one, parts_one = self.one2one(preds["one2one"], targets)
        return total_many + total_one, parts_many + parts_one


def loss_settings(hyp: dict) -> dict:
    """The loss keywords from the train settings (gains and the assigner's top-k, alpha, beta)."""
    return dict(box=hyp["box"], cls=hyp["cls"], dfl=hyp["dfl"], topk=int(hyp["tal_topk"]), alpha=hyp["tal_alpha"],
                beta=hyp["tal_beta"])


def build_loss(model, hyp: dict) -> nn.Module:
    """The loss that matches ``model``'s head: dual assignment for end-to-end (YOLOv10) heads."""
    head = model.head
    if getattr(model, "end2end", False) or hasattr(head, "set_end2end"):  # YOLOv10, whichever branch decodes
        return DualAssignmentLoss(head.nc, head.stride, head.reg_max, o2o_anneal=hyp["o2o_anneal"],
                                  **loss_settings(hyp))
    return DetectionLoss(head.nc, head.stride, head.reg_max, **loss_settings(hyp))
