"""Evaluation: COCO-exact AP, COCO json files, figures, and ``evaluate`` / ``validate_weights`` (``gnv2 val``).

Decoding head outputs (NMS / top-k) is the runtime's (``gnv2.runtime.nms``), which the deploy Detector
shares. ``gnv2.eval.plots`` is not imported here so that importing the evaluator does not load matplotlib.
"""

from gnv2.utils.lazy import lazy_getattr

from .metrics import DetMetrics, Evaluator, fitness

_LAZY = {
    "evaluate": ("gnv2.eval.validate", "evaluate"),
    "validate_weights": ("gnv2.eval.validate", "validate_weights"),
}

__getattr__ = lazy_getattr(__name__, _LAZY)


__all__ = ["DetMetrics", "Evaluator", "fitness", *_LAZY]
