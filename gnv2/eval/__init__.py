"""Evaluation: decoding head outputs (NMS / top-k), COCO-exact AP, COCO json files and figures.

``gnv2.eval.plots`` is not imported here so that importing the evaluator does not load matplotlib.
"""

from .metrics import DetMetrics, Evaluator
from .nms import postprocess

__all__ = ["DetMetrics", "Evaluator", "postprocess"]
