"""Colour jitter in HSV space through lookup tables (three 256-entry LUTs, no per-pixel Python)."""

import cv2
import numpy as np


def hsv_gains(rng, hgain=0.015, sgain=0.7, vgain=0.4):
    """Multiplicative gains for H, S, V drawn uniformly in [1 - g, 1 + g]."""
    return rng.uniform(-1, 1, 3) * np.array([hgain, sgain, vgain]) + 1


def augment_hsv(image, gains, inplace: bool = False):
    """Scale hue (wrapping at 180, OpenCV's hue range), saturation and value of a BGR uint8 image.

    ``inplace`` converts ``image`` itself (the train pipeline owns its freshly warped image): three
    passes over one buffer instead of three new images, a third less time.
    """
    if np.allclose(gains, 1.0):
        return image
    x = np.arange(256, dtype=np.float32)
    lut = np.empty((1, 256, 3), np.uint8)  # one 3-channel table: no split/merge of the planes
    lut[0, :, 0] = (x * gains[0]) % 180
    lut[0, :, 1] = np.clip(x * gains[1], 0, 255)
    lut[0, :, 2] = np.clip(x * gains[2], 0, 255)
    out = image if inplace else None
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV, dst=out)
    hsv = cv2.LUT(hsv, lut, dst=hsv if inplace else None)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR, dst=hsv)
