"""gnv2: detector training, ablation and export for livestock-barn inspection robots.

The public API: ``Model`` (one object: train / val / predict / export), ``build_model`` (the zoo), ``train``,
``Detector`` with ``dynamic_mask`` and ``filter_keypoints`` (the deploy runtime). Heavy rooms are imported lazily so that ``import gnv2`` stays fast.
"""

import os
from importlib.metadata import PackageNotFoundError, version

from gnv2.utils.checks import MAX_IMAGE_PIXELS, MAX_IMAGE_PIXELS_ENV
from gnv2.utils.lazy import lazy_getattr

# OpenCV reads its decode cap once, when it loads: set it before any room imports cv2, from gnv2's own
# limit (a second line of defence behind the header check in gnv2/datasets/image_header.py).
os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", os.environ.get(MAX_IMAGE_PIXELS_ENV, "").strip()
                      or str(MAX_IMAGE_PIXELS))

try:  # the one version number is pyproject.toml's; not part of the public names below (__all__)
    __version__ = version("gnv2")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

_LAZY = {
    "build_model": ("gnv2.models", "build_model"),
    "load_weights": ("gnv2.models.io", "load_weights"),
    "train": ("gnv2.train", "train"),
    "Model": ("gnv2.api", "Model"),
    "Detector": ("gnv2.runtime.detector", "Detector"),
    "Detections": ("gnv2.runtime.detector", "Detections"),
    "dynamic_mask": ("gnv2.runtime.detector", "dynamic_mask"),
    "filter_keypoints": ("gnv2.runtime.detector", "filter_keypoints"),
}

__getattr__ = lazy_getattr(__name__, _LAZY)


__all__ = list(_LAZY)
