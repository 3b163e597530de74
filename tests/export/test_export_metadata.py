"""Every export format round-trips its metadata and reports its parity; a file that fails parity is removed
(exit code 4) unless kept on purpose; TensorRT without tensorrt/CUDA is exit code 3, one line."""

import json

import pytest
import torch

from export_helpers import one_torch_thread_per_module, run_cli  # noqa: F401 (autouse fixture)
from gnv2 import __version__
from gnv2.runtime.metadata import build_metadata, read_metadata, read_sidecar, write_sidecar
from gnv2.runtime.backends import OnnxPredictor
from gnv2.runtime.detector import Detector
from gnv2.models import build_model
from gnv2.models.io import save_weights

NAMES = ["person", "cow"]


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    model = build_model("yolov8n", nc=2, names=NAMES)
    return save_weights(model, tmp_path_factory.mktemp("meta") / "barn.pt")


@pytest.mark.parametrize("fmt, extra", [("onnx", ["--dynamic"]), ("onnx-fp16", []), ("onnx-int8", ["--calib", "4"]),
                                        ("onnx", ["--nms", "--conf", "0.4", "--batch", "2"])])
def test_metadata_round_trips(weights, fmt, extra, tmp_path, capsys):
    out = tmp_path / "m.onnx"
    code, stdout, err = run_cli(["export", "--weights", weights, "--format", fmt, "--imgsz", 64, "--out", out, *extra],
                                capsys)
    assert code == 0, err
    (line,) = [line for line in stdout.splitlines() if line.startswith(f"parity {out} vs PyTorch on 4 ")]
    if fmt == "onnx":  # FP32 (and in-graph NMS) are held to a tolerance: the verdict is printed
        assert line.endswith(" [ok]"), line
    else:  # FP16/INT8 are judged by mAP: their differences are reported, no verdict
        diff = float(line.split("max abs diff ")[1].split()[0])
        assert 0 < diff < float("inf") and "[" not in line, line
    meta = read_metadata(out)
    assert meta["names"] == NAMES and meta["nc"] == 2
    assert meta["stride"] == [8, 16, 32] and meta["imgsz"] == [64, 64]
    assert meta["model_name"] == "yolov8n" and meta["gnv2_version"] == __version__
    assert meta["format"] == fmt and meta["end2end"] is False and meta["task"] == "detect"
    assert meta["dynamic"] is ("--dynamic" in extra)
    assert meta["batch"] == (2 if "--batch" in extra else 1)
    assert meta["nms"] == ({"conf": 0.4, "iou": 0.7, "max_det": 300} if "--nms" in extra else None)
    det = Detector(out)
    assert det.names == NAMES and det.imgsz == 64 and det.in_graph_nms is ("--nms" in extra)
    if "--nms" not in extra:
        pred = OnnxPredictor(out)
        assert (pred.names, pred.imgsz, pred.stride, pred.end2end) == (NAMES, 64, [8, 16, 32], False)
        assert tuple(pred(torch.rand(3, 3, 64, 64)).shape) == (3, 4 + 2, 64 + 16 + 4)


def test_an_export_that_fails_parity_exits_4_and_is_removed_unless_kept(weights, tmp_path, capsys, monkeypatch):
    from dataclasses import replace

    from gnv2.runtime.formats import FORMATS

    # no export can pass a negative tolerance (the tolerance lives in the table of formats)
    monkeypatch.setitem(FORMATS, "onnx", replace(FORMATS["onnx"], parity_tol=-1.0))
    out = tmp_path / "m.onnx"
    code, stdout, err = run_cli(["export", "--weights", weights, "--imgsz", 64, "--out", out], capsys)
    assert code == 4 and not out.exists()
    assert "[FAILS tolerance -1]" in stdout
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gnv2 export: error:") and "--keep-on-parity-fail" in lines[0]
    code, stdout, _ = run_cli(["export", "--weights", weights, "--imgsz", 64, "--out", out, "--keep-on-parity-fail"],
                              capsys)
    assert code == 0 and out.is_file() and read_metadata(out)["names"] == NAMES
    assert "[FAILS tolerance -1]" in stdout


def test_engine_sidecar_round_trips(tmp_path):
    meta = build_metadata(build_model("yolov8n", nc=2, names=NAMES), 320, "engine")
    engine = tmp_path / "m.engine"
    engine.write_bytes(b"\0")
    write_sidecar(engine, meta)
    assert read_sidecar(engine) == json.loads(json.dumps(meta))
    assert read_metadata(engine)["names"] == NAMES


def test_engine_without_tensorrt_is_exit_3_in_one_line(weights, capsys):
    try:
        import tensorrt  # noqa: F401

        if torch.cuda.is_available():
            pytest.skip("this machine can build TensorRT engines")
    except ImportError:
        pass
    code, out, err = run_cli(["export", "--weights", weights, "--format", "engine"], capsys)
    assert code == 3
    lines = err.strip().splitlines()
    assert len(lines) == 1 and ("TensorRT" in lines[0] or "CUDA" in lines[0])
    assert lines[0].startswith("gnv2 export: error:")
