"""examples/slam_frontend's tracker (``--replay``) against gnv2.runtime.tracker on the same detection streams:
the same ids, predicted flags and classes every frame, boxes equal to 1e-6 px, and byte-equal masks.

No model: the synthetic streams of gnv2.runtime.track_synth are written as the replay text format. Skips,
with the reason, where CMake, a C++ compiler or OpenCV's development files are missing.
"""

import json
import subprocess

import cv2
import numpy as np
import pytest

from gnv2.runtime.detector import Detections
from gnv2.runtime.track_mask import tracked_mask
from gnv2.runtime.track_synth import crossing, moving_objects, run
from gnv2.runtime.tracker import TrackerConfig
from opencv_helpers import build_slam_example

DEPLOY_CONF = 0.25


@pytest.fixture(scope="module")
def slam_frontend(tmp_path_factory):
    return build_slam_example(tmp_path_factory.mktemp("slam_build"))


def write_stream(stream, path):
    """The replay format (examples/slam_frontend/src/replay.hpp); repr() so C++ reads the very same doubles."""
    lines = ["# a gnv2 synthetic detection stream", "names " + ",".join(stream.names),
             f"size {stream.shape[1]} {stream.shape[0]}"]
    for (boxes, scores, classes, _), t in zip(stream.dets, stream.times):
        lines.append(f"frame {float(t)!r} {len(boxes)}")
        lines += [" ".join(repr(float(v)) for v in box) + f" {float(s)!r} {int(c)}"
                  for box, s, c in zip(boxes, scores, classes)]
    path.write_text("\n".join(lines) + "\n")


def replay(binary, stream_file, mask_dir, *flags):
    mask_dir.mkdir()
    done = subprocess.run([str(binary), "--replay", str(stream_file), "--mask-out", str(mask_dir)] +
                          [str(f) for f in flags], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return [json.loads(line) for line in done.stdout.splitlines()]


def reconnecting(seed):
    dt = np.random.default_rng(seed).uniform(0.025, 0.045, 120)
    dt[0], dt[40], dt[80] = 0.0, 1.5, 0.6  # one reconnect past buffer_s (ids end), one within it (ids kept)
    return moving_objects(seed, n=10, frames=120, miss_rate=0.1, times=np.cumsum(dt))


STREAMS = {
    "moving-0": lambda: moving_objects(0, n=12, frames=150, miss_rate=0.1, occlusions=[(0, 40, 10), (1, 80, 20)]),
    "moving-1": lambda: moving_objects(1, n=12, frames=150, miss_rate=0.1, low_rate=0.3, noise_px=3.0),
    "moving-2": lambda: moving_objects(2, n=20, frames=100, miss_rate=0.2, curved=1.0),
    "crowd-50": lambda: moving_objects(3, n=50, frames=60, miss_rate=0.1, shape=(1080, 1920), n_classes=3),
    "cross-same": lambda: crossing(4, same_class=True),
    "cross-other": lambda: crossing(5, same_class=False),
    "reconnect": lambda: reconnecting(6),
}


CASES = [(name, DEPLOY_CONF) for name in sorted(STREAMS)] + [("moving-0", None), ("reconnect", None)]


@pytest.mark.parametrize("name, deploy", CASES)  # the mask of the tracks + the deploy-conf detections, or tracks only
def test_cpp_tracker_and_mask_equal_python(name, deploy, slam_frontend, tmp_path):
    stream = STREAMS[name]()
    write_stream(stream, tmp_path / "dets.txt")
    flags = ["--classes", ",".join(stream.names)] + ([] if deploy is None else ["--conf", deploy])
    cpp = replay(slam_frontend, tmp_path / "dets.txt", tmp_path / "masks", *flags)
    reports = run(stream)
    assert len(cpp) == len(reports) == len(stream.times)
    predicted = 0
    for t, (report, got) in enumerate(zip(reports, cpp)):
        assert [(tb.track_id, tb.cls, tb.predicted) for tb in report] == \
               [(g["id"], g["class"], g["predicted"]) for g in got["tracks"]], f"frame {t}"
        if report:
            boxes = np.array([tb.box for tb in report])
            assert np.abs(boxes - np.array([g["box"] for g in got["tracks"]])).max() < 1e-6
            assert np.allclose([tb.age_s for tb in report], [g["age_s"] for g in got["tracks"]], atol=1e-9)
        predicted += sum(tb.predicted for tb in report)
        boxes, scores, classes, _ = stream.dets[t]
        dets = Detections(boxes, scores, classes, stream.names)
        want = tracked_mask(report, stream.shape, stream.names, classes=stream.names,
                            detections=None if deploy is None else dets.subset(dets.scores > deploy))
        mask = cv2.imread(str(tmp_path / "masks" / f"{t:06d}.png"), cv2.IMREAD_GRAYSCALE)
        assert mask is not None and np.array_equal(mask, want), f"frame {t}"
    assert predicted > 0  # the hold rule was exercised
    print(f"{name}: {len(cpp)} frames, {max(tb.track_id for r in reports for tb in r)} ids, {predicted} held boxes")


def test_cpp_hold_and_buffer_flags(slam_frontend, tmp_path):
    stream = moving_objects(8, n=8, frames=120, miss_rate=0.15, occlusions=[(0, 30, 20), (1, 60, 40)])
    write_stream(stream, tmp_path / "dets.txt")
    cpp = replay(slam_frontend, tmp_path / "dets.txt", tmp_path / "masks", "--hold", 0.2, "--buffer", 0.5)
    reports = run(stream, TrackerConfig(hold_s=0.2, buffer_s=0.5))
    assert [[(tb.track_id, tb.predicted) for tb in r] for r in reports] == \
           [[(g["id"], g["predicted"]) for g in got["tracks"]] for got in cpp]
    assert max(g["age_s"] for got in cpp for g in got["tracks"]) <= 0.2


@pytest.mark.parametrize("text, line, words", [
    ("names person,cow\nsize 64 48\nframe 0.0 1\n1 2 3\n", 4, "expected 'x1 y1 x2 y2 score cls'"),
    ("names person,cow\nframe 0.0 0\n", 2, "'names' and 'size' must come before"),
    ("names person,cow\nsize 64 48\nframe 1.0 0\nframe 0.5 0\n", 4, "before the previous frame"),
    ("names person,cow\nsize 64 48\nframe 0.0 1\n1 2 30 40 0.9 7\n", 4, "class index out of 'names'"),
    ("names person,cow\nsize 64 48\nboxes 3\n", 3, "unknown line 'boxes'"),
])
def test_replay_errors_name_the_line(text, line, words, slam_frontend, tmp_path):
    (tmp_path / "dets.txt").write_text(text)
    done = subprocess.run([str(slam_frontend), "--replay", str(tmp_path / "dets.txt")], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 1 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert f"dets.txt:{line}: " in done.stderr and words in done.stderr


def test_replay_bad_flags_exit_2(slam_frontend, tmp_path):
    for flags, words in ((["--hold", "2"], "0 <= hold <= buffer"), (["--conf", "high"], "--conf high: expected a number"),
                         (["--points"], "--points: not an option of --replay")):
        done = subprocess.run([str(slam_frontend), "--replay", str(tmp_path / "x.txt")] + flags, capture_output=True,
                              text=True, timeout=60)
        assert done.returncode == 2 and words in done.stderr, done.stderr
    done = subprocess.run([str(slam_frontend), "--replay", str(tmp_path / "absent.txt")], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 1 and "absent.txt: cannot open the detection stream" in done.stderr
