"""The fast forms of the pixel ops give the same bytes as their plain definitions."""

import cv2
import numpy as np
import pytest

from gnv2.augment.color import augment_hsv, hsv_gains
from gnv2.augment.geometry import flip_lr, flip_ud


def _hsv_by_definition(image, gains):
    """Hue scaled modulo 180, saturation and value scaled and clipped, each pixel on its own."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV).astype(np.float32)
    hsv[..., 0] = (hsv[..., 0] * gains[0]) % 180
    hsv[..., 1:] = np.clip(hsv[..., 1:] * np.asarray(gains[1:]), 0, 255)
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR)


@pytest.mark.parametrize("seed", range(4))
def test_hsv_through_one_lookup_table_equals_the_per_pixel_definition(seed):
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (48, 40, 3), dtype=np.uint8)
    gains = hsv_gains(rng, 0.5, 0.7, 0.4)
    out = augment_hsv(image, gains)
    np.testing.assert_array_equal(out, _hsv_by_definition(image, gains))
    assert not np.array_equal(out, image)


def test_flips_give_the_bytes_of_a_mirrored_copy():
    image = np.random.default_rng(0).integers(0, 256, (30, 50, 3), dtype=np.uint8)
    boxes = np.array([[1, 2, 11, 12]], np.float32)
    lr, lr_boxes = flip_lr(image, boxes)
    ud, ud_boxes = flip_ud(image, boxes)
    np.testing.assert_array_equal(lr, image[:, ::-1])
    np.testing.assert_array_equal(ud, image[::-1])
    np.testing.assert_array_equal(lr_boxes, [[39, 2, 49, 12]])
    np.testing.assert_array_equal(ud_boxes, [[1, 18, 11, 28]])
    assert lr.flags.c_contiguous and ud.flags.c_contiguous


def test_hsv_in_place_gives_the_same_bytes_and_leaves_other_inputs_alone():
    rng = np.random.default_rng(7)
    image = rng.integers(0, 256, (24, 36, 3), dtype=np.uint8)
    before = image.copy()
    gains = hsv_gains(rng, 0.5, 0.7, 0.4)
    out = augment_hsv(image, gains)
    np.testing.assert_array_equal(image, before)  # not in place: the input is kept
    own = image.copy()
    assert augment_hsv(own, gains, inplace=True) is own
    np.testing.assert_array_equal(own, out)
