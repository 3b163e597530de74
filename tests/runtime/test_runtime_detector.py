"""Detector maps boxes back onto the frame through the letterbox; dynamic_mask and filter_keypoints agree."""

import numpy as np
import pytest

from export_helpers import colour_finder_onnx, frame_with_objects
from gnv2.runtime.detector import Detections, Detector, dynamic_mask, filter_keypoints


@pytest.fixture(scope="module")
def finder(tmp_path_factory):
    return colour_finder_onnx(tmp_path_factory.mktemp("finder") / "finder.onnx", imgsz=320)


@pytest.mark.parametrize("shape, person, cow", [
    ((360, 640), (40, 60, 200, 300), (380, 150, 610, 330)),  # landscape: padded top and bottom
    ((700, 300), (10, 20, 120, 400), (150, 420, 290, 690)),  # portrait: padded left and right
])
def test_detector_boxes_land_on_objects_in_non_square_frames(finder, shape, person, cow):
    det = Detector(finder, conf=0.25)
    dets = det(frame_with_objects(*shape, person, cow))
    assert dets.names == ["person", "cow"]
    assert dets.labels == ["person", "cow"]  # sorted by score: 0.9, 0.8
    np.testing.assert_allclose(dets.scores, [0.9, 0.8], atol=1e-6)
    scale = max(shape) / 320  # one letterboxed pixel in frame pixels
    np.testing.assert_allclose(dets.boxes, np.array([person, cow], np.float32), atol=1.5 * scale)


def test_detector_batch_and_conf(finder):
    det = Detector(finder, conf=0.85)
    frames = [frame_with_objects(360, 640, (40, 60, 200, 300), (380, 150, 610, 330)),
              frame_with_objects(480, 480, (100, 100, 200, 200), (300, 300, 400, 450))]
    a, b = det.detect_batch(frames)
    assert a.labels == ["person"] and b.labels == ["person"]  # the cow's 0.8 is below conf 0.85
    np.testing.assert_allclose(b.boxes[0], [100, 100, 200, 200], atol=1.5 * 480 / 320)


def some_detections():
    boxes = np.array([[10.2, 20.7, 50.5, 80.1], [100.0, 5.0, 140.0, 45.0], [60, 60, 90, 95.5]], np.float32)
    return Detections(boxes, np.array([0.9, 0.8, 0.7], np.float32), np.array([0, 1, 2]), ["person", "cow", "gate"])


def test_dynamic_mask_covers_dilated_person_and_cow_boxes_only():
    dets = some_detections()
    mask = dynamic_mask(dets, (120, 160), dilate=8)
    assert mask.dtype == np.uint8 and mask.shape == (120, 160)
    assert set(np.unique(mask)) == {0, 255}
    # person box [10.2, 20.7, 50.5, 80.1] grown by 8 covers pixels x 2..58, y 12..88
    assert mask[12, 2] == 255 and mask[88, 58] == 255
    assert mask[11, 2] == 0 and mask[12, 1] == 0 and mask[89, 58] == 0 and mask[88, 59] == 0
    assert mask[75, 75] == 0  # the gate (class 2) is not dynamic
    assert mask[0, 100] == 255  # the cow box grown above the frame is clipped, not lost
    undilated = dynamic_mask(dets, (120, 160), dilate=0)
    assert undilated.sum() < mask.sum()
    assert dynamic_mask(dets, (120, 160), classes=None)[75, 75] == 255


def test_filter_keypoints_agrees_with_mask_everywhere():
    dets = some_detections()
    h, w = 120, 160
    rng = np.random.default_rng(0)
    for dilate in (0, 3, 8):
        for classes in (("person", "cow"), ("cow",), None):
            mask = dynamic_mask(dets, (h, w), classes=classes, dilate=dilate)
            grid = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).reshape(-1, 2)
            floats = rng.uniform([0, 0], [w, h], size=(5000, 2))
            for pts in (grid, floats):
                keep = filter_keypoints(pts, dets, classes=classes, dilate=dilate)
                pix = np.floor(pts).astype(int)
                np.testing.assert_array_equal(keep, mask[pix[:, 1], pix[:, 0]] == 0)
    assert filter_keypoints(np.zeros((0, 2)), dets).shape == (0,)


def test_unknown_mask_classes_are_an_error():
    from gnv2.utils.errors import UserError

    with pytest.raises(UserError, match="not among the model's classes"):
        dynamic_mask(some_detections(), (10, 10), classes=("horse",))
