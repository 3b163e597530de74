"""The online pipeline as a whole: HSV through LUTs, the mosaic switch, per-sample seeding, mixup."""

import cv2
import numpy as np
from augment_paint_helpers import paint_boxes, random_disjoint_boxes

from gnv2.augment.color import augment_hsv, hsv_gains
from gnv2.augment.pipeline import resolve_hyp, train_sample, val_sample
from gnv2.utils.defaults import load_defaults

K = 8  # colours: 4 images x 2 boxes


def _loader(size=128):
    """load(i) for 4 painted images whose boxes have classes 2i, 2i+1 (their colours)."""
    rng = np.random.default_rng(0)
    items = []
    for i in range(4):
        boxes = random_disjoint_boxes(rng, (size, size), 2, 30, 50)
        classes = np.array([2 * i, 2 * i + 1])
        items.append((paint_boxes((size, size), boxes, classes, K), boxes, classes))
    return lambda i: items[i]


def test_hsv_value_gain_scales_brightness_and_unit_gain_is_identity():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (32, 32, 3), dtype=np.uint8)
    np.testing.assert_array_equal(augment_hsv(image, np.ones(3)), image)
    darker = augment_hsv(image, np.array([1.0, 1.0, 0.5]))
    v0 = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)[..., 2].astype(float)
    v1 = cv2.cvtColor(darker, cv2.COLOR_BGR2HSV)[..., 2].astype(float)
    assert abs(v1.mean() / v0.mean() - 0.5) < 0.03
    gains = hsv_gains(np.random.default_rng(1), 0.015, 0.7, 0.4)
    assert np.all(np.abs(gains - 1) <= [0.015, 0.7, 0.4])


def test_resolve_hyp_fills_unset_keys_from_the_default_yaml():
    hyp = resolve_hyp({"mosaic": 0, "lr0": 0.02, "fliplr": None})
    assert hyp["mosaic"] == 0.0 and hyp["lr0"] == 0.02 and hyp["fliplr"] == load_defaults()["fliplr"] == 0.5


def test_train_sample_is_a_function_of_its_rng_and_mosaic_mixes_four_images():
    load = _loader()
    hyp = resolve_hyp({"hsv_h": 0, "hsv_s": 0, "hsv_v": 0, "scale": 0.2})
    a = train_sample(load, 0, 4, np.random.default_rng([5, 0, 0]), 128, hyp, mosaic=True)
    b = train_sample(load, 0, 4, np.random.default_rng([5, 0, 0]), 128, hyp, mosaic=True)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    images_seen = set()
    for s in range(10):
        image, boxes, classes = train_sample(load, 0, 4, np.random.default_rng([s, 0, 0]), 128, hyp, mosaic=True)
        assert image.shape == (128, 128, 3)
        images_seen |= set((classes // 2).tolist())
    assert len(images_seen) >= 3  # boxes from several source images: it is a mosaic
    for s in range(5):  # without mosaic only image 0's boxes (classes 0, 1) can appear
        _, boxes, classes = train_sample(load, 0, 4, np.random.default_rng([s, 0, 0]), 128, hyp, mosaic=False)
        assert set(classes.tolist()) <= {0, 1}


def test_mixup_keeps_both_label_sets():
    load = _loader()
    hyp = resolve_hyp({"mixup": 1.0, "mosaic": 0.0, "scale": 0.0, "translate": 0.0})
    partners = set()
    for s in range(10):
        _, _, classes = train_sample(load, 0, 4, np.random.default_rng(s), 128, hyp, mosaic=False)
        assert {0, 1} <= set(classes.tolist()) and len(classes) == 4  # its own two boxes plus the partner's
        partners |= set((classes // 2).tolist()) - {0}
    assert len(partners) >= 2


def test_val_sample_letterboxes_without_randomness():
    load = _loader()
    image, boxes, classes, (r, pad) = val_sample(load, 1, 256)
    assert image.shape == (256, 256, 3) and r == 2.0 and pad == (0, 0)
    np.testing.assert_allclose(boxes, load(1)[1] * 2)
