"""OpenVINO IR export and runner: FP32 parity against the fused torch model for every Table 6 model, BF16
within its own tolerance, the metadata round trip through rt_info, the INT8 IR (head tail kept float), the
CPU-flag precision choice, and one-line errors for broken files or a missing install."""

import sys

import numpy as np
import pytest

pytest.importorskip("openvino", reason="OpenVINO not installed (pip install gnv2[openvino])")

from export_helpers import one_torch_thread_per_module  # noqa: E402,F401 (autouse fixture)
from gnv2.export import openvino as ov_export  # noqa: E402
from gnv2.export.images import sample_frames  # noqa: E402
from gnv2.export.onnx import export_onnx  # noqa: E402
from gnv2.export.parity import FP32_TOL, check_parity, signal_weights  # noqa: E402
from gnv2.models import build_model  # noqa: E402
from gnv2.runtime import openvino_backend as ovb  # noqa: E402
from gnv2.runtime.backends import OnnxBackend  # noqa: E402
from gnv2.utils import cpu  # noqa: E402
from gnv2.utils.errors import CheckpointError, UserError, WriteError  # noqa: E402
from hostile.harness import assert_no_partial_files, read_only  # noqa: E402

TABLE6 = ["yolov5n", "yolov5s", "yolov8n", "yolov8s", "yolov10n", "yolov10s", "gnv2"]
IMGSZ = 96


@pytest.fixture(scope="module")
def frames(coco256):
    frames, source = sample_frames(2)
    assert source == "coco256"
    return frames


def export_ir(name, folder, imgsz=IMGSZ, seed=0, **kwargs):
    """(xml path, fused deploy model, metadata, onnx path) of a random-weight ``name``."""
    model = signal_weights(build_model(name, nc=2), seed=seed)
    onnx_path, deploy, meta = export_onnx(model, folder / f"{name}.onnx", imgsz=imgsz)
    xml = ov_export.write_openvino(onnx_path, folder / f"{name}.xml", deploy, meta, imgsz, log=lambda *_: None,
                                   **kwargs)
    return xml, deploy, meta, onnx_path


@pytest.fixture(scope="module")
def gnv2_ir(tmp_path_factory):
    return export_ir("gnv2", tmp_path_factory.mktemp("gnv2_ir"))


@pytest.mark.parametrize("name", TABLE6)
def test_fp32_ir_matches_fused_torch(name, frames, tmp_path):
    xml, deploy, meta, _ = export_ir(name, tmp_path)
    backend = ovb.OpenVinoBackend(xml, threads=1, precision="fp32")
    assert backend.precision == "f32"
    report = check_parity(deploy, xml, IMGSZ, frames=frames, tolerance=FP32_TOL, backend=backend)
    print(report.line())
    assert report.images == 2 and report.max_abs_score <= FP32_TOL
    assert report.passed, report.line()
    assert backend.meta["model_name"] == name


def test_bf16_run_within_its_own_tolerance(gnv2_ir, frames):
    xml, deploy, _, _ = gnv2_ir
    backend = ovb.OpenVinoBackend(xml, threads=1, precision="bf16")
    report = check_parity(deploy, xml, IMGSZ, frames=frames, backend=backend)
    print(report.line())
    assert report.max_abs_score <= ov_export.BF16_SCORE_TOL
    assert report.max_abs_box <= ov_export.BF16_BOX_TOL * IMGSZ
    if cpu.has_native_bf16():  # where BF16 is real, it differs from FP32 (else the hint fell back to f32)
        assert report.max_abs_box > FP32_TOL


def test_weights_are_stored_fp32(gnv2_ir):
    import openvino as ov

    xml = gnv2_ir[0]
    consts = [op for op in ov.Core().read_model(str(xml)).get_ops() if op.get_type_name() == "Constant"]
    types = {op.get_element_type().get_type_name() for op in consts if op.get_output_size()
             and len(op.get_output_shape(0)) == 4}  # conv kernels
    assert types == {"f32"}


def test_metadata_round_trip_equals_the_onnx_export(gnv2_ir):
    xml, _, meta, onnx_path = gnv2_ir
    ir_meta = ovb.OpenVinoBackend(xml, threads=1, precision="fp32").meta
    assert ir_meta == meta
    assert ir_meta == OnnxBackend(onnx_path, threads=1).meta
    assert ir_meta["names"] == ["class0", "class1"] and ir_meta["imgsz"] == [IMGSZ, IMGSZ]


def test_batch_of_two_on_a_batch_one_ir(gnv2_ir, frames):
    from gnv2.runtime.detector import preprocess

    backend = ovb.OpenVinoBackend(gnv2_ir[0], threads=1, precision="fp32")
    x = preprocess(frames, IMGSZ)[0].numpy()
    both = backend.run(x)
    assert both.shape[0] == 2
    np.testing.assert_array_equal(both[1:], backend.run(x[1:]))


def test_int8_ir_keeps_the_decode_tail_float_and_runs(tmp_path, frames):
    import openvino as ov

    lines = []
    model = build_model("yolov8n", nc=2)
    onnx_path, deploy, meta = export_onnx(model, tmp_path / "q.onnx", imgsz=64)
    xml = ov_export.write_openvino(onnx_path, tmp_path / "q.xml", deploy, meta, 64, int8=True,
                                   frames=frames + frames, log=lines.append)
    assert "4 frames" in lines[0]
    ir = ov.Core().read_model(str(xml))

    def quantized(op):
        """Whether the conv's weights come from an INT8 constant (through NNCF's dequantizing Convert/Multiply)."""
        node = op.input_value(1).get_node()
        while node.get_type_name() != "Constant":
            node = node.input_value(0).get_node()
        return node.get_element_type().get_type_name() == "i8"

    convs = {op.get_friendly_name(): quantized(op) for op in ir.get_ops() if op.get_type_name() == "Convolution"}
    assert convs["/layers.0/conv/Conv/WithoutBiases"]  # the backbone is INT8
    assert convs["/layers.22/cv2.0/cv2.0.0/conv/Conv/WithoutBiases"]  # so are the head branches' first convs
    assert convs["/layers.22/cv2.0/cv2.0.2/Conv/WithoutBiases"]  # and their last convs (the reference's scope;
    assert convs["/layers.22/cv3.2/cv3.2.2/Conv/WithoutBiases"]  # --keep-head-float: test below)
    assert not convs["/layers.22/dfl/conv/Conv"]  # the DFL expectation stays float
    assert sum(convs.values()) == len(convs) - 1
    out = ovb.OpenVinoBackend(xml, threads=1).run(np.zeros((1, 3, 64, 64), np.float32))
    assert out.shape == (1, 6, 84) and np.isfinite(out).all()
    assert_no_partial_files(tmp_path)


@pytest.fixture
def nncf_call(monkeypatch):
    """nncf.quantize replaced by a recorder: the dict of keywords it was called with (the model comes back)."""
    import nncf

    seen = {}

    def fake_quantize(model, dataset, **params):
        seen.update(params)
        return model

    monkeypatch.setattr(nncf, "quantize", fake_quantize)
    return seen


@pytest.mark.parametrize("flags, fix", [({"avx2", "avx512_vnni"}, "DISABLE"), ({"avx2"}, "ENABLE")])
def test_overflow_fix_only_where_the_cpu_lacks_vnni(flags, fix, gnv2_ir, nncf_call):
    import nncf

    seen = nncf_call
    xml, deploy, meta, onnx_path = gnv2_ir
    inputs = [np.zeros((1, 3, IMGSZ, IMGSZ), np.float32)]
    import openvino as ov

    ov_export.quantize(ov.convert_model(str(onnx_path)), onnx_path, deploy, inputs, flags=flags, log=lambda *_: None)
    assert seen["advanced_parameters"].overflow_fix.name == fix
    from nncf.quantization.range_estimator import RangeEstimatorParametersSet

    assert seen["advanced_parameters"].activations_range_estimator_params == RangeEstimatorParametersSet.MINMAX
    assert seen["preset"] == nncf.QuantizationPreset.MIXED and seen["subset_size"] == 1
    assert len(seen["ignored_scope"].names) > 10


def test_the_dfc_gates_directional_depthwise_convs_stay_float(gnv2_ir, nncf_call):
    """GNV2's 1x5 / 5x1 depthwise convs (two per DFC gate) are in NNCF's ignored scope, and no other conv."""
    import openvino as ov

    xml, deploy, meta, onnx_path = gnv2_ir
    ir = ov.convert_model(str(onnx_path))
    names = ov_export.directional_depthwise(ir)
    gates = sum(type(m).__name__ == "DFCAttention" for m in deploy.modules())
    assert gates > 0 and len(names) == 2 * gates
    assert all("/horizontal/" in n or "/vertical/" in n for n in names)
    ov_export.quantize(ir, onnx_path, deploy, [np.zeros((1, 3, IMGSZ, IMGSZ), np.float32)], log=lambda *_: None)
    ignored = set(nncf_call["ignored_scope"].names)
    assert set(names) <= ignored
    square = [op.get_friendly_name() for op in ir.get_ops() if op.get_type_name() == "GroupConvolution"
              and op.get_friendly_name() not in names]
    assert square and not ignored & set(square)  # the 3x3 / 5x5 depthwise convs are quantized


@pytest.mark.parametrize("keep_head", [None, True, False])
def test_the_head_choice_reaches_nncf(keep_head, tmp_path, nncf_call):
    """OpenVINO INT8 leaves the head's last convs to NNCF by default (``--quantize-head``, as the reference's
    export does); ``--keep-head-float`` puts them in its ignored scope with the decode tail, as ONNX INT8 does."""
    from gnv2.export.exporter import export

    seen = nncf_call
    model = build_model("yolov8n", nc=2)
    export(model, "openvino-int8", imgsz=64, out=tmp_path / "q-int8.xml", calib=2, parity=False, progress=False,
           int8_keep_head=keep_head, log=lambda *_: None)
    names = seen["ignored_scope"].names
    last = [n for n in names if "/cv2.0.2/" in n or "/cv3.2.2/" in n]
    assert any("/dfl/" in n for n in names)  # the decode tail stays float either way
    assert bool(last) == bool(keep_head)


@pytest.mark.parametrize("flags, keep_head", [([], None), (["--quantize-head"], False), (["--keep-head-float"], True)])
def test_export_cli_head_flags(flags, keep_head):
    """No flag leaves the choice to each format's writer; the two flags exclude each other."""
    from gnv2.cli import build_parser

    args = build_parser().parse_args(["export", "--weights", "w.pt", "--format", "openvino-int8", *flags])
    assert args.int8_keep_head is keep_head
    with pytest.raises(SystemExit):
        build_parser().parse_args(["export", "--weights", "w.pt", "--quantize-head", "--keep-head-float"])


@pytest.mark.parametrize("flags, expected", [({"avx512f", "amx_bf16", "amx_tile"}, "bf16"),
                                             ({"avx512f", "avx512_bf16"}, "bf16"),
                                             ({"avx2", "fma"}, "f32"), (set(), "f32")])
def test_precision_follows_the_cpu_flags(flags, expected, gnv2_ir, monkeypatch):
    import openvino.properties.hint as hints

    real_bf16 = cpu.has_native_bf16()
    monkeypatch.setattr(cpu, "cpu_flags", lambda: frozenset(flags))
    backend = ovb.OpenVinoBackend(gnv2_ir[0], threads=1)
    assert backend.precision == expected
    compiled = backend.compiled.get_property(hints.inference_precision).get_type_name()
    if expected == "f32" or real_bf16:
        assert compiled == expected  # (a CPU without BF16 compiles a bf16 hint as f32)
    assert ovb.OpenVinoBackend(gnv2_ir[0], threads=1, precision="fp32").precision == "f32"


def test_unknown_precision_is_one_line():
    with pytest.raises(UserError, match="--precision int4: choose fp32 or bf16"):
        ovb.choose_precision("int4")


def one_line(excinfo, *words):
    text = str(excinfo.value)
    assert "\n" not in text and all(w in text for w in words), text


def test_broken_files_are_one_checkpoint_error_line(gnv2_ir, tmp_path):
    xml = gnv2_ir[0]
    good_xml, good_bin = xml.read_bytes(), xml.with_suffix(".bin").read_bytes()
    cases = {
        "truncated-bin": (good_xml, good_bin[: len(good_bin) // 2], "not a loadable OpenVINO IR"),
        "garbage-xml": (b"<net><layers", good_bin, "not a loadable OpenVINO IR"),
        "empty-xml": (b"", good_bin, "file is empty"),
        "missing-bin": (good_xml, None, "weights file not found"),
    }
    for stem, (xml_bytes, bin_bytes, words) in cases.items():
        path = tmp_path / f"{stem}.xml"
        path.write_bytes(xml_bytes)
        if bin_bytes is not None:
            path.with_suffix(".bin").write_bytes(bin_bytes)
        with pytest.raises(CheckpointError) as e:
            ovb.OpenVinoBackend(path, threads=1)
        one_line(e, str(path if stem != "missing-bin" else path.with_suffix(".bin")), words)
    with pytest.raises(CheckpointError) as e:
        ovb.OpenVinoBackend(tmp_path / "absent.xml")
    one_line(e, "absent.xml", "not found")


def test_ir_without_gnv2_metadata_is_not_a_gnv2_export(gnv2_ir, tmp_path):
    import openvino as ov

    plain = tmp_path / "plain.xml"
    ov.save_model(ov.convert_model(str(gnv2_ir[3])), str(plain))  # an IR of gnv2's graph, no rt_info of ours
    with pytest.raises(CheckpointError) as e:
        ovb.OpenVinoBackend(plain)
    one_line(e, str(plain), "not a gnv2 export")
    mangled = tmp_path / "mangled.xml"
    model = ov.convert_model(str(gnv2_ir[3]))
    ov_export.set_metadata(model, {"names": "oops", "imgsz": [0, 0], "stride": [8]})
    ov.save_model(model, str(mangled))
    with pytest.raises(CheckpointError) as e:
        ovb.OpenVinoBackend(mangled)
    one_line(e, str(mangled), "not a gnv2 export", "corrupt")


def test_folder_with_one_xml_opens_like_the_reference_layout(gnv2_ir, tmp_path):
    folder = tmp_path / "m_openvino_model"
    folder.mkdir()
    xml = gnv2_ir[0]
    (folder / "m.xml").write_bytes(xml.read_bytes())
    (folder / "m.bin").write_bytes(xml.with_suffix(".bin").read_bytes())
    assert ovb.OpenVinoBackend(folder, threads=1, precision="fp32").path == folder / "m.xml"


def test_out_must_be_an_xml(gnv2_ir, tmp_path):
    xml, deploy, meta, onnx_path = gnv2_ir
    with pytest.raises(UserError, match="written as NAME.xml"):
        ov_export.write_openvino(onnx_path, tmp_path / "model.bin", deploy, meta, IMGSZ)


def test_read_only_folder_is_one_write_error_and_leaves_nothing(gnv2_ir, tmp_path):
    xml, deploy, meta, onnx_path = gnv2_ir
    with read_only(tmp_path / "ro") as ro:
        with pytest.raises(WriteError) as e:
            ov_export.write_openvino(onnx_path, ro / "m.xml", deploy, meta, IMGSZ)
        one_line(e, "cannot write", str(ro / "m.xml"))
        assert list(ro.iterdir()) == []


def test_without_openvino_one_line_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "openvino", None)  # `import openvino` raises ImportError
    with pytest.raises(UserError) as e:
        ovb.OpenVinoBackend("any.xml")
    one_line(e, "pip install gnv2[openvino]")
    monkeypatch.setitem(sys.modules, "nncf", None)
    with pytest.raises(UserError) as e:
        ov_export.import_nncf()
    one_line(e, "pip install gnv2[openvino]")


def test_telemetry_is_opted_out_unless_the_user_chose(monkeypatch):
    from openvino_telemetry import Telemetry

    monkeypatch.delenv("OPENVINO_TELEMETRY_OPTOUT", raising=False)
    ovb.import_openvino()
    assert Telemetry.opted_out_by_env()
    monkeypatch.setenv("OPENVINO_TELEMETRY_OPTOUT", "0")  # a user who opted in keeps their choice
    ovb.import_openvino()
    assert not Telemetry.opted_out_by_env()


def test_compiled_model_leaves_the_process_threads_alone(gnv2_ir):
    """What could slow torch or ONNX Runtime beside OpenVINO: a pinned affinity mask or a changed thread count."""
    import os

    import openvino.properties as props
    import torch

    affinity, torch_threads = os.sched_getaffinity(0), torch.get_num_threads()
    backend = ovb.OpenVinoBackend(gnv2_ir[0], threads=1, precision="fp32")
    backend.run(np.zeros((1, 3, IMGSZ, IMGSZ), np.float32))
    assert os.sched_getaffinity(0) == affinity and torch.get_num_threads() == torch_threads
    assert backend.compiled.get_property("ENABLE_CPU_PINNING") is False
    assert backend.compiled.get_property(props.inference_num_threads) == 1
    assert backend.compiled.get_property(props.num_streams) == 1


def test_dynamic_ir_runs_other_sizes_and_batches(frames, tmp_path):
    model = signal_weights(build_model("yolov8n", nc=2), seed=1)
    onnx_path, deploy, meta = export_onnx(model, tmp_path / "dyn.onnx", imgsz=64, dynamic=True)
    xml = ov_export.write_openvino(onnx_path, tmp_path / "dyn.xml", deploy, meta, 64)
    backend = ovb.OpenVinoBackend(xml, threads=1, precision="fp32")
    assert backend.fixed_size is None and backend.meta["dynamic"] is True
    for size in (64, 128):
        report = check_parity(deploy, xml, size, frames=frames, tolerance=FP32_TOL, backend=backend)
        assert report.images == 2 and report.passed, report.line()


def test_accuracy_aware_int8_stays_within_the_drop_asked_for(frames, tmp_path):
    import openvino as ov

    model = signal_weights(build_model("yolov8n", nc=2))
    onnx_path, deploy, meta = export_onnx(model, tmp_path / "aa.onnx", imgsz=64)
    inputs = [ov_export.as_input(f, 64) for f in frames + frames]
    xml = ov_export.write_openvino(onnx_path, tmp_path / "aa.xml", deploy, meta, 64, int8=True, frames=inputs,
                                   accuracy_aware=0.01, log=lambda *_: None)
    core = ov.Core()
    fp32 = ovb.compile_ir(core, ov.convert_model(str(onnx_path)), 1, "f32")
    int8 = ovb.compile_ir(core, core.read_model(str(xml)), 1, "f32")
    fidelity, _ = ov_export.output_fidelity(fp32, inputs)(int8, inputs)
    assert 0.99 - 1e-6 <= fidelity <= 1.0
    assert ovb.OpenVinoBackend(xml, threads=1).meta == meta


def test_val_scores_an_ir_as_it_scores_the_onnx(gnv2_ir, frames):
    """``gnv2 val --weights model.xml``: open_predictor gives the IR's names, size and end2end as for the
    ONNX export, and raw outputs of the same shape that agree with it (BF16 here where the CPU has it)."""
    import torch

    from gnv2.runtime.detector import preprocess
    from gnv2.runtime.loader import open_predictor

    xml, _, _, onnx_path = gnv2_ir
    ir, names, size, end2end = open_predictor(xml, torch.device("cpu"))
    ref, ref_names, ref_size, ref_end2end = open_predictor(onnx_path, torch.device("cpu"))
    assert (names, size, end2end) == (ref_names, ref_size, ref_end2end) == (["class0", "class1"], IMGSZ, False)
    x = preprocess(frames, IMGSZ)[0]
    a, b = ir(x), ref(x)
    assert a.shape == b.shape == (2, 4 + 2, b.shape[2])
    assert float(np.corrcoef(a.flatten().numpy(), b.flatten().numpy())[0, 1]) > 0.999
