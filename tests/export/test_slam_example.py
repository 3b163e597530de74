"""examples/slam_frontend, the C++ SLAM front end on OpenCV's DNN module, against ``gnv2.Detector`` on the
same frame and the same exported file: the same boxes (within 1 px) and classes, the same dynamic mask, and
the same kept / dropped split of the same ORB keypoints (ORB itself differs between OpenCV versions, so
the example prints its points and gnv2's ``filter_keypoints`` judges exactly those).

Skips, with the reason, where CMake, a C++ compiler or OpenCV's development files are missing.
"""

import json
import subprocess

import cv2
import numpy as np
import pytest

import gnv2
from export_helpers import one_torch_thread_per_module  # noqa: F401 (autouse fixture)
from gnv2.export.exporter import export
from gnv2.export.images import sample_frames, shared_coco256, synthetic_frames
from opencv_helpers import MIN_IOU_MARGIN, MIN_SCORE_MARGIN, PLANTED_NAMES, build_slam_example, well_planted_model

IMGSZ = 320


@pytest.fixture(scope="module")
def slam_frontend(tmp_path_factory):
    return build_slam_example(tmp_path_factory.mktemp("slam_build"))


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    """(PNG path, BGR array): a 480 x 426 crop of a real photo (thin letterbox bands), else a synthetic frame.

    PNG, so that both sides decode the same pixels whatever JPEG library each OpenCV was built with.
    """
    if shared_coco256() is not None:
        image = sample_frames(1)[0][0]
        image = np.ascontiguousarray(cv2.resize(image, (640, 426))[:, 80:560])
    else:
        image = synthetic_frames(1, shape=(426, 480))[0]
    path = tmp_path_factory.mktemp("slam_frame") / "frame.png"
    assert cv2.imwrite(str(path), image)
    return path, image


def run_example(binary, *args):
    done = subprocess.run([str(binary)] + [str(a) for a in args], capture_output=True, text=True, timeout=120)
    return done.returncode, done.stdout, done.stderr


def match(py, cpp):
    """For each gnv2 detection, the index of the C++ detection of its class with the nearest box (L-inf px)."""
    cpp_boxes = np.array([d["box"] for d in cpp], np.float64).reshape(-1, 4)
    cpp_classes = np.array([d["class"] for d in cpp])
    dist = np.abs(py.boxes[:, None].astype(np.float64) - cpp_boxes[None]).max(-1)
    dist[py.classes[:, None] != cpp_classes[None]] = np.inf
    return dist.argmin(1), dist.min(1)


@pytest.mark.parametrize("name", ["yolov8n", "yolov10n"])  # class-wise NMS, and the one-to-one head's top-k
def test_cpp_example_matches_gnv2_detector(name, slam_frontend, frame, tmp_path):
    frame_path, image = frame
    model, margins = well_planted_model(name, image, IMGSZ)
    # detections exist by construction, and no float noise between runtimes can move a score across conf
    # or an IoU across NMS's cut
    assert margins["score_margin_over_noise"] > MIN_SCORE_MARGIN and margins["iou_margin"] > MIN_IOU_MARGIN, margins
    path = export(model, "onnx-opencv", imgsz=IMGSZ, out=tmp_path / f"{name}.onnx", parity=False)
    code, out, err = run_example(slam_frontend, path, frame_path, "--points", "--mask", tmp_path / "mask.png")
    assert code == 0, err
    got = json.loads(out)
    want = gnv2.Detector(str(path))(image)

    assert len(want) >= 3 and set(want.labels) == set(PLANTED_NAMES), want.labels
    assert len(got["detections"]) == len(want)
    nearest, dist = match(want, got["detections"])
    assert len(set(nearest.tolist())) == len(want) and dist.max() <= 1.0, dist
    cpp_scores = np.array([got["detections"][i]["score"] for i in nearest])
    assert np.abs(cpp_scores - want.scores).max() < 1e-4
    assert [got["detections"][i]["dynamic"] for i in nearest] == [n in ("person", "cow") for n in want.labels]
    print(f"{name} on OpenCV {got['opencv']}: {len(want)} boxes, max diff {dist.max():.3g} px; "
          f"keypoints {got['keypoints']}")

    kept, dropped = np.array(got["points"]["kept"]).reshape(-1, 2), np.array(got["points"]["dropped"]).reshape(-1, 2)
    assert got["keypoints"] == {"detected": len(kept) + len(dropped), "kept": len(kept), "dropped": len(dropped)}
    assert len(kept) > 0 and len(dropped) > 0  # the filter has work on both sides
    assert gnv2.filter_keypoints(kept, want).all()
    assert not gnv2.filter_keypoints(dropped, want).any()
    mask = cv2.imread(str(tmp_path / "mask.png"), cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(mask, gnv2.dynamic_mask(want, image.shape))


def test_cpp_example_errors_are_one_line(slam_frontend, frame, tmp_path):
    frame_path, _ = frame
    (tmp_path / "plain.onnx").write_bytes(b"")  # a file without the onnx-opencv sidecar
    code, out, err = run_example(slam_frontend, tmp_path / "plain.onnx", frame_path)
    assert code == 1 and out == "" and len(err.strip().splitlines()) == 1
    assert "plain.onnx.json" in err and "--format onnx-opencv" in err
    code, _, err = run_example(slam_frontend, tmp_path / "m.onnx", frame_path, "--conf", "high")
    assert code == 2 and "--conf high: expected a number" in err
    code, _, err = run_example(slam_frontend, tmp_path / "plain.onnx", tmp_path / "missing.png")
    assert code == 1 and "missing.png: not a readable image" in err
    code, _, err = run_example(slam_frontend, tmp_path / "absent.onnx", frame_path)
    assert code == 1 and "absent.onnx: model file not found" in err


def test_cpp_track_mode_matches_detector_track(slam_frontend, frame, tmp_path):
    """The model-driven ``--track`` mode over a short sequence against ``Detector.track`` on the same file:
    the same ids, classes and boxes (within 1 px) each frame, and the same mask. The thresholds sit at the
    planted model's score cut, so a new track starts from every planted box on the first frame."""
    from gnv2.runtime.tracker import TrackerConfig

    frame_path, image = frame
    model, margins = well_planted_model("yolov8n", image, IMGSZ)
    assert margins["score_margin_over_noise"] > MIN_SCORE_MARGIN and margins["iou_margin"] > MIN_IOU_MARGIN, margins
    path = export(model, "onnx-opencv", imgsz=IMGSZ, out=tmp_path / "yolov8n.onnx", parity=False)
    cut = {"high": 0.25, "low": 0.25, "new_track": 0.25}
    flags = ["--track-high", 0.25, "--track-low", 0.25, "--track-new", 0.25, "--conf", 0.25, "--fps", 10]
    (tmp_path / "masks").mkdir()
    code, out, err = run_example(slam_frontend, path, frame_path, frame_path, frame_path, "--track", *flags,
                                 "--mask-out", tmp_path / "masks")
    assert code == 0, err
    records = [json.loads(line) for line in out.splitlines()]
    detector = gnv2.Detector(str(path), conf=0.25, tracker=TrackerConfig(**cut))
    assert len(records) == 3
    for i, record in enumerate(records):
        want = detector.track(image, t=i / 10)
        assert len(want) >= 3 and record["t"] == i / 10
        assert [t["id"] for t in record["tracks"]] == want.ids == list(range(1, len(want) + 1))
        assert [t["class"] for t in record["tracks"]] == [tb.cls for tb in want.tracked]
        cpp_boxes = np.array([t["box"] for t in record["tracks"]])
        assert np.abs(cpp_boxes - np.array([tb.box for tb in want.tracked])).max() <= 1.0
        assert len(record["detections"]) == len(want.detections)
        mask = cv2.imread(str(tmp_path / "masks" / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
        assert np.array_equal(mask, want.mask)


def test_cpp_track_mode_refuses_bad_flags(slam_frontend, frame, tmp_path):
    frame_path, _ = frame
    code, _, err = run_example(slam_frontend, tmp_path / "m.onnx", frame_path, "--track", "--fps", 0)
    assert code == 2 and "--fps: expected a value > 0" in err
    code, _, err = run_example(slam_frontend, tmp_path / "m.onnx", frame_path, "--track", "--hold", 2)
    assert code == 2 and "--hold and --buffer" in err
    code, _, err = run_example(slam_frontend, tmp_path / "m.onnx", "--track")
    assert code == 2 and "at least one FRAME" in err
