"""`gnv2 predict --features orb`: ORB keypoints split by the dynamic-feature filter, drawn green (kept) and
red (dropped) beside the boxes, with counts in the per-frame record equal to filter_keypoints' split of the
same points. The detector is a constructed ONNX graph that finds the red (person) and green (cow)
rectangle of the frame, so the boxes exist by construction."""

import json

import cv2
import numpy as np
import pytest

from export_helpers import colour_finder_onnx, frame_with_objects, run_cli
from gnv2.runtime.detector import Detector, dynamic_mask, filter_keypoints
from gnv2.runtime.features import DROPPED_BGR, KEPT_BGR, KeypointFilter
from gnv2.runtime.predict import annotate

PERSON, COW = (40, 60, 200, 300), (380, 150, 610, 330)


@pytest.fixture(scope="module")
def finder(tmp_path_factory):
    return colour_finder_onnx(tmp_path_factory.mktemp("finder") / "finder.onnx", imgsz=320)


def textured_frame():
    """The two coloured rectangles on a grey checkerboard: ORB corners inside the mask and outside it."""
    frame = frame_with_objects(360, 640, PERSON, COW)
    yy, xx = np.mgrid[:360, :640]
    board = ((yy // 24 + xx // 24) % 2 == 1)
    background = np.all(frame == 30, axis=2)
    frame[board & background] = 110  # grey: never red or green to the finder
    return frame


def orb_split(frame, detections, n=1000):
    """The reference split: OpenCV's ORB with n features, then gnv2's filter_keypoints."""
    kps = cv2.ORB_create(nfeatures=n).detect(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), None)
    points = np.array([kp.pt for kp in kps], np.float32).reshape(-1, 2)
    return points, filter_keypoints(points, detections)


def test_cli_records_the_filters_split_of_the_same_points(finder, tmp_path, capsys):
    frame = textured_frame()
    cv2.imwrite(str(tmp_path / "f.png"), frame)  # lossless: the CLI sees these exact pixels
    code, out, err = run_cli(["predict", "--weights", finder, "--source", tmp_path / "f.png", "--out", tmp_path / "o",
                              "--features", "orb"], capsys)
    assert code == 0, err
    record = json.loads((tmp_path / "o" / "f.json").read_text())
    assert [d["name"] for d in record["detections"]] == ["person", "cow"]
    dets = Detector(finder)(frame)
    points, keep = orb_split(frame, dets)
    assert record["features"] == {"detector": "orb", "keypoints": len(points), "kept": int(keep.sum()),
                                  "dropped": int((~keep).sum())}
    assert record["features"]["kept"] > 50 and record["features"]["dropped"] > 20  # both sides of the filter
    assert cv2.imread(str(tmp_path / "o" / "f.jpg")).shape == (360, 640, 3)
    code, out, err = run_cli(["predict", "--weights", finder, "--source", tmp_path / "f.png", "--out", tmp_path / "n"],
                             capsys)
    assert code == 0 and "features" not in json.loads((tmp_path / "n" / "f.json").read_text())


def test_drawn_points_are_green_where_kept_and_red_where_dropped(finder):
    frame = textured_frame()
    dets = Detector(finder)(frame)
    split = KeypointFilter(dets.names)(frame, dets)
    points, keep = orb_split(frame, dets)
    np.testing.assert_array_equal(split.points, points)
    np.testing.assert_array_equal(split.keep, keep)
    np.testing.assert_array_equal(split.mask, dynamic_mask(dets, frame.shape))
    img = annotate(frame, dets, split)
    px = np.floor(points).astype(int)
    centre = img[px[:, 1], px[:, 0]]
    assert (centre[~keep] == DROPPED_BGR).all()  # dropped points are drawn last
    near_dropped = np.array([np.abs(px[~keep] - p).max(1).min() <= 4 if (~keep).any() else False for p in px])
    assert (centre[keep & ~near_dropped] == KEPT_BGR).all()
    assert (keep & ~near_dropped).sum() > 50
    assert split.mask[px[~keep, 1], px[~keep, 0]].all() and not split.mask[px[keep, 1], px[keep, 0]].any()


def test_a_model_without_dynamic_classes_warns_once_and_drops_no_keypoint(tmp_path, capsys, caplog):
    # issue 21: the default mask classes missing are a warning and an empty mask (a named one is refused)
    other = colour_finder_onnx(tmp_path / "other.onnx", imgsz=320, names=("sheep", "dog"))
    cv2.imwrite(str(tmp_path / "f.png"), textured_frame())
    code, out, err = run_cli(["predict", "--weights", other, "--source", tmp_path / "f.png", "--out", tmp_path / "o",
                              "--features", "orb"], capsys)
    assert code == 0, err
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and "no class 'person' or 'cow'" in warnings[0], warnings
    features = json.loads((tmp_path / "o" / "f.json").read_text())["features"]
    assert features["keypoints"] > 0 and features["dropped"] == 0
