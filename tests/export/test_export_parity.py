"""ONNX FP32 parity for every zoo model: the exported file's raw outputs equal the fused PyTorch model's on
real coco256 images. Large scales (m, l, x, b) are exported by benchmarks/export_parity.py (or here with
GNV2_EXPORT_ALL=1) to keep the suite fast; their graphs are the n/s graphs with wider layers."""

import os

import pytest
import torch

from export_helpers import one_torch_thread_per_module  # noqa: F401 (autouse fixture)
from gnv2.export.images import sample_frames
from gnv2.runtime.detector import preprocess
from gnv2.export.onnx import export_onnx
from gnv2.export.parity import FP32_TOL, check_parity, signal_weights
from gnv2.models import build_model, list_models, resolve

HEAVY_SCALES = {"m", "l", "x", "b"}
IMGSZ = 160


def parity_models():
    names = list_models()
    if os.environ.get("GNV2_EXPORT_ALL"):
        return names
    return [n for n in names if resolve(n)[1] not in HEAVY_SCALES]


@pytest.fixture(scope="module")
def frames(coco256):
    frames, source = sample_frames(2)
    assert source == "coco256"
    return frames


@pytest.mark.parametrize("name", parity_models())
def test_onnx_raw_outputs_match_fused_torch(name, frames, tmp_path):
    model = signal_weights(build_model(name, nc=2))
    path, deploy, meta = export_onnx(model, tmp_path / f"{name}.onnx", imgsz=IMGSZ)
    report = check_parity(deploy, path, IMGSZ, frames=frames, tolerance=FP32_TOL)
    x, _ = preprocess(frames, IMGSZ)
    with torch.no_grad():
        ref = deploy(x).numpy()
    assert ref[:, 4:].std() > 1e-3, "outputs must depend on the image for the check to mean anything"
    print(report.line())
    assert report.max_abs_score <= FP32_TOL
    # boxes: no further from a float64 run of the same model than 1e-4 px or (pixels are where float32 runs
    # out of digits) twice PyTorch's own float32 error against it
    assert report.passed, report.line()
    assert meta["model_name"] == name


def test_boxes_are_judged_against_the_exact_answer_not_pytorchs_rounding():
    from gnv2.export.parity import ParityReport, passes

    def report(export_err, torch_err, apart, score=1e-6):
        return ParityReport("m.onnx", "coco256", 4, max(apart, score), max_abs_box=apart, max_abs_score=score,
                            torch_f32_box_error=torch_err, export_f64_box_error=export_err)

    # the demo's trained GNV2: both near the exact boxes, 8.5e-4 px apart (over twice PyTorch's error)
    assert passes(report(4.83e-4, 3.71e-4, 8.54e-4), FP32_TOL)
    assert not passes(report(9e-4, 3.71e-4, 9e-4), FP32_TOL)  # the export itself further than the bound
    assert passes(report(9e-5, 1e-6, 9e-5), FP32_TOL)  # the 1e-4 px floor
    assert not passes(report(1e-3, 1e-6, 1e-3), FP32_TOL)
    assert not passes(report(1e-5, 1e-5, 1e-5, score=2e-4), FP32_TOL)  # scores: within FP32_TOL of PyTorch


def test_dynamic_export_matches_at_other_sizes_and_batches(frames, tmp_path):
    model = signal_weights(build_model("yolov8n", nc=2), seed=1)
    path, deploy, _ = export_onnx(model, tmp_path / "dyn.onnx", imgsz=IMGSZ, dynamic=True)
    for size in (128, 224):
        report = check_parity(deploy, path, size, frames=frames, tolerance=FP32_TOL)
        assert report.images == 2
        assert report.passed, report.line()
