"""INT8 weight bits: ``--int8-weights auto`` keeps the candidate whose outputs are closer to the FP32 export on
this CPU (8-bit weights saturate onnxruntime's 16-bit pair sums on CPUs without VNNI); INT8 with in-graph NMS
exports and reports its parity instead of failing FP32's half-pixel tolerance."""

import shutil

import numpy as np
import pytest

from export_helpers import one_torch_thread_per_module, run_cli  # noqa: F401 (autouse fixture)
from gnv2.export import export
from gnv2.export.images import sample_frames
from gnv2.export.int8 import choose_weight_bits, detections_error, output_error
from gnv2.export.parity import signal_weights
from gnv2.models import build_model
from gnv2.models.io import save_weights
from gnv2.runtime.metadata import read_metadata
from gnv2.utils.errors import UserError

IMGSZ = 64


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    model = signal_weights(build_model("yolov8n", nc=2, names=["person", "cow"]))
    return save_weights(model, tmp_path_factory.mktemp("int8w") / "barn.pt")


def raw_output(rng, anchors=50, nc=2):
    xy = rng.uniform(10, 50, (1, 2, anchors))
    wh = rng.uniform(4, 20, (1, 2, anchors))
    scores = rng.uniform(0, 1, (1, nc, anchors))
    return np.concatenate([xy, wh, scores], 1).astype(np.float32)


def test_output_error_grows_with_score_and_box_errors():
    rng = np.random.default_rng(0)
    ref = raw_output(rng)
    assert output_error(ref, ref) == pytest.approx(0, abs=1e-6)
    scores, boxes, both = ref.copy(), ref.copy(), ref.copy()
    scores[:, 4:] += 0.05
    boxes[:, :2] += 3.0
    both[:, 4:] += 0.05
    both[:, :2] += 3.0
    e_scores, e_boxes, e_both = output_error(ref, scores), output_error(ref, boxes), output_error(ref, both)
    assert e_scores == pytest.approx(0.05, rel=1e-4)  # every confident anchor, every class, off by 0.05
    assert 0 < e_boxes < 1 and e_both == pytest.approx(e_scores + e_boxes, rel=1e-4)


def test_output_error_without_confident_anchors_uses_the_best_ones():
    ref = raw_output(np.random.default_rng(1), anchors=300)
    ref[:, 4:] *= 0.1  # nothing above 0.25
    worse = ref.copy()
    worse[:, :2] += 2.0
    assert output_error(ref, worse) > 0


def test_detections_error_counts_missing_and_moved_detections():
    ref = [np.array([[0, 10, 10, 30, 30, 0.9, 0], [0, 40, 40, 60, 60, 0.8, 1]], np.float32)]
    assert detections_error(ref, ref) == pytest.approx(0)
    missing = [ref[0][:1]]
    assert detections_error(ref, missing) == pytest.approx(1 / 3)  # one of three detections unmatched
    other_class = [ref[0].copy()]
    other_class[0][1, 6] = 0
    assert detections_error(ref, other_class) == pytest.approx(2 / 4)  # the class-1 box matches nothing
    assert detections_error([ref[0][:0]], [ref[0][:0]]) == 0


def test_auto_keeps_the_candidate_closer_to_fp32(weights, tmp_path):
    fp32 = export(weights, "onnx", imgsz=IMGSZ, out=tmp_path / "fp32.onnx", log=lambda line: None)
    int8 = export(weights, "onnx-int8", imgsz=IMGSZ, calib=4, int8_weights="8", out=tmp_path / "int8.onnx",
                  log=lambda line: None)
    same = shutil.copy(fp32, tmp_path / "same.onnx")  # a candidate with no error at all
    frames, _ = sample_frames(4)
    lines = []
    assert choose_weight_bits(fp32, {"8": int8, "7": same}, frames, IMGSZ, None, lines.append) == "7"
    assert choose_weight_bits(fp32, {"8": same, "7": int8}, frames, IMGSZ, None, lines.append) == "8"
    assert lines[0].startswith("int8 weights: 8-bit error ") and lines[0].endswith("-> 7-bit"), lines[0]
    assert "7-bit error 0.0000" in lines[0]


@pytest.mark.parametrize("extra, choice_line", [([], True), (["--nms"], True), (["--int8-weights", "7"], False)])
def test_int8_export_cli(weights, extra, choice_line, tmp_path, capsys):
    out = tmp_path / "m.onnx"
    code, stdout, err = run_cli(["export", "--weights", weights, "--format", "onnx-int8", "--imgsz", IMGSZ,
                                 "--calib", 4, "--out", out, *extra], capsys)
    assert code == 0, err
    choices = [line for line in stdout.splitlines() if line.startswith("int8 weights: ")]
    assert len(choices) == int(choice_line), stdout
    if choice_line:
        assert choices[0].endswith(("-> 8-bit", "-> 7-bit")), choices[0]
    (parity,) = [line for line in stdout.splitlines() if line.startswith("parity ")]
    assert "FAILS" not in parity and "[ok]" not in parity, parity  # INT8 is reported, judged by mAP
    assert out.exists()
    assert bool(read_metadata(out)["nms"]) == ("--nms" in extra)


def test_bad_weight_bits_are_refused(weights, tmp_path, capsys):
    with pytest.raises(UserError, match="--int8-weights '6'"):
        export(weights, "onnx-int8", imgsz=IMGSZ, int8_weights="6", out=tmp_path / "m.onnx")
    with pytest.raises(SystemExit) as exit_info:
        run_cli(["export", "--weights", weights, "--format", "onnx-int8", "--int8-weights", "6"], capsys)
    assert exit_info.value.code == 2
    assert not (tmp_path / "m.onnx").exists()
