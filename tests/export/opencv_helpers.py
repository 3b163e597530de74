"""Helpers of the OpenCV tests: the distribution's OpenCV (through its Python, in a subprocess), the C++
example built once, and a detector whose detections exist by construction."""

import copy
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torchvision.ops import box_convert, box_iou

from gnv2.export.parity import signal_weights
from gnv2.models import build_model
from gnv2.runtime.detector import preprocess

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "slam_frontend"
FORWARD_SCRIPT = Path(__file__).with_name("opencv_forward.py")
# the OpenCV a C++ program on this system links is the one its Python's python3-opencv wraps
SYSTEM_PYTHON = os.environ.get("GNV2_OPENCV_PYTHON", "/usr/bin/python3")


def system_opencv_python():
    """(python path, OpenCV version) of the distribution's Python with cv2, or pytest.skip with the reason."""
    py = Path(SYSTEM_PYTHON)
    if not py.is_file():
        pytest.skip(f"{py} not found: the distribution's OpenCV is tested through its Python "
                    f"(apt-get install python3-opencv, or set GNV2_OPENCV_PYTHON)")
    if py.resolve() == Path(sys.executable).resolve():
        pytest.skip(f"{py} is the test interpreter itself; set GNV2_OPENCV_PYTHON to the system Python")
    probe = subprocess.run([str(py), "-c", "import cv2, numpy; print(cv2.__version__)"], capture_output=True,
                           text=True, timeout=60)
    if probe.returncode != 0:
        pytest.skip(f"{py} has no cv2: apt-get install python3-opencv (the distribution's OpenCV, as a C++ "
                    f"program would link it)")
    return str(py), probe.stdout.strip()


def run_system_opencv(python, x, models, work):
    """({model path: output array or None}, {model path: status}, version) of each model on ``x`` in that OpenCV."""
    work = Path(work)
    np.save(work / "input.npy", np.ascontiguousarray(x, np.float32))
    done = subprocess.run([python, str(FORWARD_SCRIPT), str(work / "input.npy"), str(work)] + [str(m) for m in models],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    info = json.loads(done.stdout.strip().splitlines()[-1])
    outputs = {str(m): np.load(work / (Path(m).stem + ".npy")) if info["models"][str(m)] == "ok" else None
               for m in models}
    return outputs, info["models"], info["opencv"]


def build_slam_example(build_dir):
    """Path of the built examples/slam_frontend binary, or pytest.skip naming what is missing."""
    missing = [tool for tool in ("cmake", "c++") if shutil.which(tool) is None]
    if missing:
        pytest.skip(f"{' and '.join(missing)} not found: the C++ example needs CMake and a C++17 compiler "
                    f"(apt-get install cmake g++ libopencv-dev)")
    configure = subprocess.run(["cmake", "-S", str(EXAMPLE), "-B", str(build_dir), "-DCMAKE_BUILD_TYPE=Release"],
                               capture_output=True, text=True, timeout=300)
    if configure.returncode != 0 and "OpenCV" in configure.stdout + configure.stderr:
        pytest.skip("OpenCV's development files not found by CMake (apt-get install libopencv-dev): "
                    + (configure.stderr.strip().splitlines() or ["?"])[0][:200])
    assert configure.returncode == 0, configure.stdout[-2000:] + configure.stderr[-2000:]
    build = subprocess.run(["cmake", "--build", str(build_dir), "-j", "2"], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    return Path(build_dir) / "slam_frontend"


PLANTED_NAMES = ("person", "cow", "dog")  # two dynamic classes and one the mask must ignore
PLANTED_LEVEL = 2  # stride 32: the level whose logits, on random weights, are furthest apart


def class_logits(model, x, level):
    """(nc, anchors of ``level``) class logits before the bias, in float64 and in float32."""
    out = []
    branch = (model.head.one2one_cv3 if model.end2end else model.head.cv3)[level][-1]
    hook = branch.register_forward_hook(lambda m, i, o: out.append((o[0] - m.bias.view(-1, 1, 1)).flatten(1)))
    with torch.no_grad():
        copy.deepcopy(model).double()(x.double())
        model(x)
    hook.remove()
    return out[0], out[1].double()


def planted_model(name, frame, imgsz, conf=0.25, iou=0.7, per_class=range(2, 12), seed=0):
    """A ``signal_weights`` zoo model made to detect a few objects of every class on ``frame``, by construction.

    Boxes: every side's DFL distribution peaks at bin 1 (boxes about two strides wide). Scores: all levels but
    one are switched off (bias -30); there each class's bias puts the cut between two consecutive logits of
    the model on this frame, at the widest gap among ranks 2-11, so 2-11 anchors per class pass ``conf``.
    Returns (model, margins): the cut's half-gap over float32's own error on those logits (runtimes differ
    by about that error, so a large ratio means no anchor can cross the cut), and the smallest distance of
    a same-class candidate pair's IoU from ``iou`` (NMS's cut).
    """
    model = signal_weights(build_model(name, names=list(PLANTED_NAMES)), seed=seed).eval()
    head = model.head
    boxes, classes = (head.one2one_cv2, head.one2one_cv3) if model.end2end else (head.cv2, head.cv3)
    for branch in boxes:
        branch[-1].weight.data *= 0.1
        bias = torch.zeros(4, head.reg_max)
        bias[:, 1] = 8.0
        branch[-1].bias.data = bias.reshape(-1)
    for branch in classes:
        branch[-1].bias.data[:] = -30.0
    x, _ = preprocess([frame], imgsz)
    exact, single = class_logits(model, x, PLANTED_LEVEL)
    noise = float((exact - single).abs().max())
    target, half_gaps = classes[PLANTED_LEVEL][-1], []
    for c, z in enumerate(exact.sort(1, descending=True).values):
        gap, k = max((float(z[k - 1] - z[k]), k) for k in per_class)
        target.bias.data[c] = math.log(conf / (1 - conf)) - float(z[k - 1] + z[k]) / 2
        half_gaps.append(gap / 2)
    return model, {"score_margin_over_noise": min(half_gaps) / max(noise, 1e-12),
                   "iou_margin": iou_margin(model, x, conf, iou)}


MIN_SCORE_MARGIN = 50  # the cut's half-gap over float32's error on this CPU: no runtime's noise crosses it
MIN_IOU_MARGIN = 1e-2


def well_planted_model(name, frame, imgsz, seeds=range(8)):
    """``planted_model`` with the first seed whose margins clear MIN_SCORE_MARGIN and MIN_IOU_MARGIN.

    float32's error on the logits, and so each seed's margin, differs from CPU to CPU (a seed that clears
    50x on one machine gave 29x on another); trying the next seed keeps the margin, not the machine, fixed.
    """
    for seed in seeds:
        model, margins = planted_model(name, frame, imgsz, seed=seed)
        if margins["score_margin_over_noise"] > MIN_SCORE_MARGIN and margins["iou_margin"] > MIN_IOU_MARGIN:
            break
    return model, dict(margins, seed=seed)


def iou_margin(model, x, conf, iou):
    """Smallest |IoU - iou| over same-class pairs of candidates above ``conf`` (inf for one-to-one heads)."""
    if model.end2end:
        return float("inf")
    with torch.no_grad():
        out = copy.deepcopy(model).double()(x.double())[0]
    score, cls = out[4:].max(0)
    keep = score > conf
    boxes, cls = box_convert(out[:4, keep].T, "cxcywh", "xyxy"), cls[keep]
    same = (cls[:, None] == cls[None]) & ~torch.eye(len(cls), dtype=torch.bool)
    gaps = (box_iou(boxes, boxes) - iou).abs()[same]
    return float(gaps.min()) if len(gaps) else float("inf")
