"""gnv2: detector training, ablation and export for livestock-barn inspection robots.

The public API: ``build_model`` (the zoo), ``train``, ``Detector`` with ``dynamic_mask`` and
``filter_keypoints`` (the deploy runtime). Heavy rooms are imported lazily so that ``import gnv2`` stays fast.
"""

from gnv2.utils.lazy import lazy_getattr

__version__ = "0.1.0"

_LAZY = {
    "build_model": ("gnv2.models", "build_model"),
    "load_weights": ("gnv2.models.io", "load_weights"),
    "train": ("gnv2.train", "train"),
    "Detector": ("gnv2.runtime.detector", "Detector"),
    "Detections": ("gnv2.runtime.detector", "Detections"),
    "dynamic_mask": ("gnv2.runtime.detector", "dynamic_mask"),
    "filter_keypoints": ("gnv2.runtime.detector", "filter_keypoints"),
}

__getattr__ = lazy_getattr(__name__, _LAZY)


__all__ = list(_LAZY) + ["__version__"]
