"""Augmentation ops on (image, boxes, classes) arrays: the online train pipeline and the offline x5 ops.

Nothing here reads files or knows a dataset layout; ``gnv2.datasets`` feeds these functions.
"""

from gnv2.augment.geometry import flip_lr, flip_ud, letterbox, random_affine
from gnv2.augment.mosaic import mosaic4
from gnv2.augment.pipeline import resolve_hyp, train_sample, val_sample

__all__ = ["flip_lr", "flip_ud", "letterbox", "mosaic4", "random_affine", "resolve_hyp", "train_sample",
           "val_sample"]
