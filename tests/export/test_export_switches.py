"""The reference's export switches (``int8=True``, ``half=True``) name entries of the table of formats, on the
CLI (``--int8`` / ``int8=true``) and in the Python API, and a pair with no entry is one line saying why."""

import onnx
import pytest

from export_helpers import one_torch_thread_per_module  # noqa: F401 (autouse fixture)
from gnv2 import Model
from gnv2.cli import build_parser
from gnv2.cli.key_value import command_parser, translate
from gnv2.export.exporter import calibration
from gnv2.models import build_model
from gnv2.models.io import save_weights
from gnv2.runtime.formats import FORMATS, export_formats, get_format, switched_format
from gnv2.utils.errors import UserError


def test_each_switch_names_the_tables_int8_or_fp16_entry():
    assert switched_format("onnx", int8=True).name == "onnx-int8"
    assert switched_format("onnx", half=True).name == "onnx-fp16"
    assert switched_format("openvino", int8=True).name == "openvino-int8"
    assert switched_format("engine", int8=True, half=True).name == "engine"
    for name in export_formats():  # no switch: the format itself; an INT8 entry with --int8 stays itself
        assert switched_format(name) is FORMATS[name]
        for switch, target in FORMATS[name].switches:
            assert target in FORMATS
            if switch == "int8" and target != "engine":  # an engine calibrates INT8 in the same entry
                assert FORMATS[target].int8, (name, target)
            if switch == "half":
                assert not FORMATS[target].int8 and FORMATS[target].name in ("onnx-fp16", "engine")


@pytest.mark.parametrize("name, int8, half, says", [
    ("openvino", False, True, "keeps FP32 weights"),
    ("openvino-int8", False, True, "--precision"),
    ("onnx", True, True, "--format onnx --int8 --half: onnx-int8 has no FP16 variant"),
    ("onnx-opencv", True, False, "onnx-opencv has no INT8 variant (formats that do: onnx, onnx-int8,"),
    ("onnx-fp16", True, False, "no INT8 variant"),
])
def test_a_switch_without_an_entry_is_one_line_saying_why(name, int8, half, says):
    with pytest.raises(UserError) as err:
        switched_format(name, int8=int8, half=half)
    assert says in str(err.value) and "\n" not in str(err.value)


def test_cli_takes_int8_as_a_flag_and_as_the_references_key_value():
    parser = build_parser()
    sub = command_parser(parser, "export")
    argv = translate(["weights=m.pt", "format=openvino", "int8=true"], sub)
    args = parser.parse_args(["export", *argv])
    assert (args.format, args.int8, args.half, args.int8_weights) == ("openvino", True, False, "auto")
    # before --int8 existed argparse took it as an abbreviation of --int8-weights and wanted a value
    args = parser.parse_args(["export", "--weights", "m.pt", "--format", "onnx", "--int8"])
    assert args.int8 and args.int8_weights == "auto"
    args = parser.parse_args(["export", *translate(["weights=m.pt", "half=true"], sub)])
    assert args.half and not args.int8


def test_engine_int8_calibrates_without_calib():
    engine = get_format("engine")
    assert calibration(engine, None, None) is None  # FP16 engine: no frames
    frames = calibration(engine, None, 3, int8=False)
    assert len(frames) == 3
    # --int8 alone: the frames an INT8 format calibrates on by default
    assert len(calibration(engine, None, None, int8=True)) == len(calibration(get_format("onnx-int8"), None, None))


def test_api_export_with_the_references_switches_writes_the_int8_and_fp16_files(tmp_path):
    model = build_model("yolov8n", nc=2)
    weights = tmp_path / "tiny.pt"
    save_weights(model, weights)
    int8 = Model(str(weights)).export(format="onnx", int8=True, imgsz=64, calib=4, int8_weights="8", parity=False)
    assert int8.name == "tiny-int8.onnx"
    ops = {n.op_type for n in onnx.load(str(int8)).graph.node}
    assert ops & {"QuantizeLinear", "QLinearConv", "ConvInteger"}, ops
    fp16 = Model(str(weights)).export(format="onnx", half=True, imgsz=64, parity=False)
    assert fp16.name == "tiny-fp16.onnx"
    types = {t.data_type for t in onnx.load(str(fp16)).graph.initializer}
    assert onnx.TensorProto.FLOAT16 in types
