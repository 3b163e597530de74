"""Classes the model lacks (issue 21), in Python: named ones (``classes=``, ``--classes``, mask classes) are
refused in one line naming the missing class and the model's classes; the default mask classes (person,
cow) missing are a warning, once, and nothing masked for them. The C++ front end's side of the same rule:
tests/export/test_slam_missing_classes.py."""

import cv2
import numpy as np
import pytest

from export_helpers import colour_finder_onnx, frame_with_objects, run_cli
from gnv2.runtime.classes import DYNAMIC_CLASSES, shown_names
from gnv2.runtime.detector import Detector, Detections, dynamic_mask
from gnv2.utils.errors import UserError

H, W = 120, 160
PERSON, DOG = (10, 20, 50, 80), (90, 30, 140, 100)  # red = class 0, green = class 1 for the colour finder


@pytest.fixture(scope="module")
def no_cow(tmp_path_factory):
    """A detector of person (red) and dog (green): no cow."""
    return colour_finder_onnx(tmp_path_factory.mktemp("nocow") / "nocow.onnx", imgsz=64, names=("person", "dog"))


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("clip") / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
    for _ in range(3):
        writer.write(frame_with_objects(H, W, PERSON, DOG))
    writer.release()
    return path


def warnings_of(caplog):
    return [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]


@pytest.mark.parametrize("classes", [["cow"], ["person", "cow"], [5], "cow"])
def test_detector_refuses_named_classes_the_model_lacks(no_cow, classes):
    with pytest.raises(UserError) as e:
        Detector(no_cow, classes=classes)
    message = str(e.value)
    assert "\n" not in message and "not among the model's classes (2 classes: person, dog)" in message
    assert ("'cow'" if "cow" in classes else "[5]") in message


def test_detector_classes_keep_only_those(no_cow):
    frame = frame_with_objects(H, W, PERSON, DOG)
    assert Detector(no_cow)(frame).labels == ["person", "dog"]
    assert Detector(no_cow, classes=["dog"])(frame).labels == ["dog"]
    assert Detector(no_cow, classes=[0])(frame).labels == ["person"]


def test_default_mask_classes_missing_warn_once_and_mask_only_the_others(no_cow, video, caplog):
    results = list(Detector(no_cow).stream(video))
    assert len(results) == 3
    assert warnings_of(caplog) == ["the model has no class 'cow' (its 2 classes: person, dog): nothing is masked "
                                   "for it (the default mask classes: person, cow)"]
    x1, y1, x2, y2 = PERSON
    for r in results:
        assert r.detections.labels == ["person", "dog"]
        assert r.mask[y1:y2, x1:x2].all()  # the person is masked
        assert not r.mask[:, 80:].any()  # the dog (x 90..140, grown by 8 px) is not


def test_tracking_warns_once_per_detector(no_cow, caplog):
    det = Detector(no_cow)
    frame = frame_with_objects(H, W, PERSON, DOG)
    for i in range(3):
        det.track(frame, t=i / 10)
    assert len(warnings_of(caplog)) == 1


@pytest.mark.parametrize("classes", [("person", "cow"), ("cow",)])
def test_named_mask_classes_the_model_lacks_are_refused(no_cow, video, classes):
    with pytest.raises(UserError, match=r"\['cow'\] are not among the model's classes \(2 classes: person, dog\)"):
        next(Detector(no_cow).stream(video, classes=classes))
    dets = Detections(np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64), ["person", "dog"])
    with pytest.raises(UserError, match="'cow'"):
        dynamic_mask(dets, (H, W), classes=classes)
    assert not dynamic_mask(dets, (H, W), classes=DYNAMIC_CLASSES).any()  # the default: no error


def test_predict_cli_refuses_a_missing_class_in_one_line(no_cow, tmp_path, capsys):
    cv2.imwrite(str(tmp_path / "f.png"), frame_with_objects(H, W, PERSON, DOG))
    code, out, err = run_cli(["predict", "--weights", no_cow, "--source", tmp_path / "f.png", "--out", tmp_path / "o",
                              "classes=cow"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "'cow'" in err and "person, dog" in err, err
    assert not (tmp_path / "o").exists()


def test_a_refusal_lists_only_the_first_classes():
    names = [f"c{i}" for i in range(80)]
    assert shown_names(names) == "80 classes: c0, c1, c2, c3, c4, c5, c6, c7, ..."
