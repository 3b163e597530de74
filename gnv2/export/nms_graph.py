"""Post-processing as a traceable torch module, so ``--nms`` exports end in final detections.

The output is one (N, 7) tensor ``[batch_index, x1, y1, x2, y2, score, class]`` over the whole batch,
sorted by score within each image, in input (letterboxed) pixels. It computes what
``gnv2.runtime.nms.postprocess(multi_label=False)`` computes: best class per anchor, score > conf,
class-wise NMS, at most ``max_det`` per image; for end-to-end (YOLOv10) heads a top-k instead of NMS.
"""

import torch
from torch import nn
from torchvision.ops import box_convert, nms


class DetectionsHead(nn.Module):
    """``model`` followed by score filtering and class-wise NMS (or top-k), traced into the ONNX graph."""

    def __init__(self, model, conf, iou, max_det, topk=None):
        super().__init__()
        self.model = model
        self.conf, self.iou, self.max_det = float(conf), float(iou), int(max_det)
        self.end2end = bool(getattr(model, "end2end", False))
        self.topk = topk  # end2end only: how many (anchor, class) pairs per image enter the conf filter

    def forward(self, x):
        pred = self.model(x)  # (B, 4 + nc, A)
        boxes = box_convert(pred[:, :4].transpose(1, 2), "cxcywh", "xyxy")  # (B, A, 4)
        scores = pred[:, 4:].transpose(1, 2)  # (B, A, nc)
        if self.end2end:
            return self.top_pairs(boxes, scores)
        return self.suppress(boxes, scores)

    def suppress(self, boxes, scores):
        b, a, nc = scores.shape
        score, cls = scores.max(2)  # (B, A)
        image = torch.arange(b, device=boxes.device).view(b, 1).expand(b, a)
        flat_boxes = boxes.reshape(-1, 4)
        # Class-wise (and image-wise) NMS in one call: shift each (image, class) group into its own
        # coordinate range. The span comes from all anchors (never empty, unlike the filtered set) and
        # covers negative coordinates, which the usual ``max + 1`` offset would let overlap.
        span = flat_boxes.max() - flat_boxes.min() + 1.0
        keep = (score > self.conf).reshape(-1)
        flat_boxes, score, cls, image = flat_boxes[keep], score.reshape(-1)[keep], cls.reshape(-1)[keep], \
            image.reshape(-1)[keep]
        group = (image * nc + cls).to(flat_boxes.dtype)
        idx = nms(flat_boxes + (group * span)[:, None], score, self.iou)
        return self.pack(image[idx], flat_boxes[idx], score[idx], cls[idx], b)

    def top_pairs(self, boxes, scores):
        b, a, nc = scores.shape
        values, flat_idx = scores.reshape(b, a * nc).topk(self.topk, dim=1)  # (B, k), sorted
        anchor, cls = flat_idx // nc, flat_idx % nc
        picked = torch.gather(boxes, 1, anchor.unsqueeze(-1).expand(b, self.topk, 4))
        image = torch.arange(b, device=boxes.device).view(b, 1).expand(b, self.topk)
        keep = (values > self.conf).reshape(-1)
        return self.pack(image.reshape(-1)[keep], picked.reshape(-1, 4)[keep], values.reshape(-1)[keep],
                         cls.reshape(-1)[keep], b)

    def pack(self, image, boxes, score, cls, b):
        """Keep the first ``max_det`` rows of each image (rows arrive sorted by score) and stack columns."""
        one_hot = (image[:, None] == torch.arange(b, device=image.device)[None]).to(torch.int64)
        rank = (one_hot.cumsum(0) * one_hot).sum(1) - 1
        keep = rank < self.max_det
        cols = (image[keep].to(boxes.dtype)[:, None], boxes[keep], score[keep][:, None],
                cls[keep].to(boxes.dtype)[:, None])
        return torch.cat(cols, 1)

