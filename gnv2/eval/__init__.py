"""Evaluation: COCO-exact AP, COCO json files, figures, and ``validate.evaluate`` / ``validate_weights``
(``gnv2 val``). Decoding head outputs (NMS / top-k) is the runtime's (``gnv2.runtime.nms``), which the
deploy Detector shares. ``gnv2.eval.plots`` is not imported here, so the evaluator does not load matplotlib.
"""

from .metrics import DetMetrics, Evaluator, fitness

__all__ = ["DetMetrics", "Evaluator", "fitness"]
