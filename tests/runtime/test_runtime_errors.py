"""A corrupt, truncated or foreign ONNX file fails with one clear line, from the API and from the CLI."""

import onnx
import pytest
from onnx import TensorProto, helper

from export_helpers import colour_finder_onnx, run_cli
from gnv2.runtime.backends import OnnxPredictor
from gnv2.runtime.detector import Detector
from gnv2.utils.errors import CheckpointError


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return colour_finder_onnx(tmp_path_factory.mktemp("good") / "good.onnx", imgsz=64)


def truncated(good, tmp_path):
    data = good.read_bytes()
    path = tmp_path / "truncated.onnx"
    path.write_bytes(data[: len(data) // 2])
    return path


def garbage(good, tmp_path):
    path = tmp_path / "garbage.onnx"
    path.write_bytes(b"this is not a protobuf \x00\xff\xfe" * 50)
    return path


def foreign(good, tmp_path):
    """A valid ONNX model without gnv2 metadata."""
    x = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 8, 8])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 3, 8, 8])
    model = helper.make_model(helper.make_graph([helper.make_node("Relu", ["images"], ["y"])], "g", [x], [y]),
                              opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    path = tmp_path / "foreign.onnx"
    onnx.save(model, str(path))
    return path


def empty(good, tmp_path):
    path = tmp_path / "empty.onnx"
    path.write_bytes(b"")
    return path


BAD = {"truncated": truncated, "garbage": garbage, "foreign": foreign, "empty": empty}


@pytest.mark.parametrize("kind", BAD)
@pytest.mark.parametrize("loader", [Detector, OnnxPredictor])
def test_bad_onnx_raises_one_line_checkpoint_error(good, kind, loader, tmp_path):
    path = BAD[kind](good, tmp_path)
    with pytest.raises(CheckpointError) as e:
        loader(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg
    assert ("gnv2 export" in msg) if kind == "foreign" else ("corrupt or truncated" in msg or "empty" in msg)


@pytest.mark.parametrize("kind", ["truncated", "garbage"])
def test_cli_val_and_predict_print_one_line_for_bad_onnx(good, kind, tmp_path, capsys):
    from gnv2.datasets.synth import generate

    path = BAD[kind](good, tmp_path)
    data = generate(tmp_path / "synth", n=4, imgsz=64, seed=0)
    for argv in (["val", "--weights", path, "--data", data, "--workers", 0],
                 ["predict", "--weights", path, "--source", tmp_path / "synth", "--out", tmp_path / "p"]):
        code, out, err = run_cli(argv, capsys)
        lines = err.strip().splitlines()
        assert code == 2
        assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in err
        assert lines[0].startswith(f"gnv2 {argv[0]}: error:")
