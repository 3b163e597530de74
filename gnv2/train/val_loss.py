"""Validation losses: the training loss on the validation batches, from the same forward pass that is scored.

The head alone is switched to its training output (the raw per-level maps the loss takes); every layer
stays in eval mode, so BatchNorm uses its running statistics and nothing is updated. The decoded
predictions are the head's own ``decode`` of those maps, i.e. exactly what eval mode returns, so the
metrics do not change by computing the losses beside them.
"""

import torch
from torch import nn


class PredictWithMaps(nn.Module):
    """Wraps a DetectionModel: ``forward(x) -> (decoded (B, 4+nc, A), raw head output for the loss)``."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    @property
    def end2end(self):
        return self.model.end2end

    def forward(self, x):
        head = self.model.head
        head.training = True  # this module only: its convs and BatchNorms stay in eval mode
        try:
            raw = self.model(x)
        finally:
            head.training = False
        if isinstance(raw, dict):  # YOLOv10: the branch its end2end decodes with (one-to-many when False)
            return head.decode(raw["one2one" if self.model.end2end else "one2many"]), raw
        return head.decode(raw), raw


def batch_loss(loss_fn):
    """``evaluate``'s loss hook: (raw head output, targets) -> the per-image (box, cls, dfl) losses."""

    def loss(raw, targets):
        with torch.no_grad():
            return loss_fn(raw, targets)[1].float().cpu()

    return loss
