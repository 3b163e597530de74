"""The runtime: the one door to a model file, and what a robot runs.

``load_model`` / ``open_backend`` / ``open_predictor`` turn a zoo name, a model YAML, a gnv2 ``.pt``, an
``.onnx`` or an ``.engine`` into a model or a runner with its names, stride and trained size; ``Detector``
with ``dynamic_mask`` and ``filter_keypoints`` is the deploy runtime a SLAM front end calls. It sits below
train, eval and export (all of which load models through it) and imports none of them.
"""

from gnv2.utils.lazy import lazy_getattr

_LAZY = {
    "load_model": ("gnv2.runtime.loader", "load_model"),
    "open_backend": ("gnv2.runtime.loader", "open_backend"),
    "open_predictor": ("gnv2.runtime.loader", "open_predictor"),
    "OnnxPredictor": ("gnv2.runtime.backends", "OnnxPredictor"),
    "Detector": ("gnv2.runtime.detector", "Detector"),
    "Detections": ("gnv2.runtime.detector", "Detections"),
    "dynamic_mask": ("gnv2.runtime.slam", "dynamic_mask"),
    "filter_keypoints": ("gnv2.runtime.slam", "filter_keypoints"),
    "read_metadata": ("gnv2.runtime.metadata", "read_metadata"),
}

__getattr__ = lazy_getattr(__name__, _LAZY)


__all__ = list(_LAZY)
