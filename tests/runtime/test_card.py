"""The deploy card: one record of a model's facts, equal for its .pt, .onnx and OpenVINO IR; fallbacks from
configs/deploy/defaults.yaml only; precision chosen from the CPU's flags (mocked here), never by timing."""

import dataclasses
import importlib.util

import pytest

from gnv2.export.exporter import export
from gnv2.models import build_model
from gnv2.models.io import save_weights
from gnv2.runtime.card import card_from_meta, describe
from gnv2.runtime.detector import Detector
from gnv2.runtime.formats import open_file
from gnv2.runtime.loader import file_card, load_model, model_card
from gnv2.utils import cpu, defaults
from gnv2.utils.errors import UserError

NAMES = ["person", "cow"]
HAS_OPENVINO = importlib.util.find_spec("openvino") is not None


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A .pt as training saves it (trained at 96, best-F1 conf 0.37) and its FP32 ONNX export."""
    root = tmp_path_factory.mktemp("card")
    model = build_model("yolov8n", nc=2, names=NAMES)
    pt = save_weights(model, root / "barn.pt", extra={"config": {"imgsz": 96}, "conf": 0.37})
    onnx = export(pt, "onnx", out=root / "barn.onnx", log=lambda *a: None)
    return pt, onnx


def test_a_models_facts_are_the_same_card_for_pt_and_onnx(trained):
    pt, onnx = trained
    a, b = file_card(pt), file_card(onnx)
    assert a.facts() == b.facts()
    assert a.facts() == {"model_name": "yolov8n", "names": NAMES, "stride": [8, 16, 32], "imgsz": [96, 96],
                         "end2end": False, "conf": 0.37, "nms": None}
    assert (a.format, b.format) == ("torch", "onnx") and a.dynamic and not b.dynamic
    assert (b.conf, b.iou, b.max_det) == (0.37, 0.7, 300)  # saved conf; iou/max_det from the defaults file


@pytest.mark.skipif(not HAS_OPENVINO, reason="openvino is not installed (pip install 'gnv2[openvino]')")
def test_the_openvino_ir_carries_the_same_card(trained, tmp_path):
    pt, _ = trained
    xml = export(pt, "openvino", out=tmp_path / "barn.xml", log=lambda *a: None)
    assert file_card(xml).facts() == file_card(pt).facts()
    assert file_card(xml).format == "openvino"


def test_fallbacks_come_from_the_deploy_defaults_file_only(tmp_path, monkeypatch):
    """Weights that record no size or conf take the file's values: change the file, the card follows."""
    loaded = load_model(build_model("yolov8n", nc=2, names=NAMES))
    assert (model_card(loaded).size, model_card(loaded).conf) == (640, 0.25)
    moved = tmp_path / "defaults.yaml"
    moved.write_text("imgsz: 320\nconf: 0.4\niou: 0.55\nmax_det: 50\n")
    monkeypatch.setattr(defaults, "DEPLOY_DEFAULTS", moved)
    card = model_card(loaded)
    assert (card.imgsz, card.conf, card.iou, card.max_det, card.saved_conf) == ((320, 320), 0.4, 0.55, 50, None)


def test_in_graph_nms_thresholds_are_the_graphs_and_the_card_is_frozen(trained, tmp_path):
    pt, _ = trained
    path = export(pt, "onnx", nms=True, iou=0.6, max_det=40, out=tmp_path / "nms.onnx", log=lambda *a: None)
    card = file_card(path)
    assert dict(card.nms) == {"conf": 0.37, "iou": 0.6, "max_det": 40}
    assert (card.conf, card.iou, card.max_det) == (0.37, 0.6, 40)
    assert "in-graph NMS" in describe(card) and "conf 0.37 (saved best-F1)" in describe(card)
    with pytest.raises(dataclasses.FrozenInstanceError):
        card.conf = 0.1
    with pytest.raises(TypeError):
        card.nms["iou"] = 0.1  # read-only mapping: no consumer changes it for another


def test_detector_takes_the_card_and_the_users_thresholds_over_it(trained):
    pt, onnx = trained
    det = Detector(onnx, iou=0.5)
    assert (det.conf, det.iou, det.max_det, det.imgsz, det.names) == (0.37, 0.5, 300, 96, NAMES)
    assert det.card.iou == 0.5 and det.card.facts() == file_card(pt).facts()
    with pytest.raises(UserError, match="--max-det 0: must be >= 1"):
        Detector(onnx, max_det=0)


def test_card_from_meta_reads_what_the_file_says_and_defaults_the_rest():
    meta = {"names": ["a"], "stride": [8, 16, 32], "imgsz": [64, 64], "conf": None, "nms": None}
    card = card_from_meta(meta, defaults={"imgsz": 640, "conf": 0.3, "iou": 0.45, "max_det": 9})
    assert (card.imgsz, card.conf, card.iou, card.max_det) == ((64, 64), 0.3, 0.45, 9)


@pytest.mark.parametrize("flags, requested, offered, expected", [
    ({"avx2", "amx_bf16", "amx_tile"}, None, ("fp32", "bf16"), "bf16"),  # Sapphire Rapids: AMX
    ({"avx512f", "avx512_bf16"}, None, ("fp32", "bf16"), "bf16"),  # Cooper Lake / Zen 4: AVX-512-BF16
    ({"avx2", "avx512f", "avx512_vnni"}, None, ("fp32", "bf16"), "fp32"),  # VNNI but no BF16
    ({"amx_bf16"}, "fp32", ("fp32", "bf16"), "fp32"),  # --precision fp32 forces
    ({"amx_bf16"}, None, ("fp32",), "fp32"),  # ONNX Runtime CPU: FP32 only, whatever the CPU
])
def test_precision_follows_the_cpu_flags(flags, requested, offered, expected):
    assert cpu.choose_precision(requested, offered, flags=flags) == expected
    assert cpu.precision_reason(expected, flags).startswith(expected)


def test_precision_refuses_what_the_runtime_lacks():
    with pytest.raises(UserError, match="offers fp32 only"):
        cpu.choose_precision("bf16", ("fp32",), flags={"amx_bf16"})
    with pytest.raises(UserError, match="choose one of fp32, bf16"):
        cpu.choose_precision("int4", ("fp32", "bf16"))


def test_cpu_flags_are_read_from_the_flags_line(tmp_path, monkeypatch):
    fake = tmp_path / "cpuinfo"
    fake.write_text("processor\t: 0\nmodel name\t: Test CPU\nflags\t\t: fpu sse2 avx2 amx_bf16\n\nprocessor\t: 1\n")
    monkeypatch.setattr(cpu, "CPUINFO", fake)
    cpu.cpu_flags.cache_clear()
    try:
        assert cpu.cpu_flags() == frozenset({"fpu", "sse2", "avx2", "amx_bf16"})
        assert cpu.has_native_bf16() and cpu.cpu_model() == "Test CPU"
        fake.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx2\n")
        cpu.cpu_flags.cache_clear()
        assert not cpu.has_native_bf16()
    finally:
        cpu.cpu_flags.cache_clear()


@pytest.mark.skipif(not HAS_OPENVINO, reason="openvino is not installed (pip install 'gnv2[openvino]')")
@pytest.mark.parametrize("native, requested, expected", [(True, None, "bf16"), (False, None, "f32"),
                                                         (True, "fp32", "f32")])
def test_openvino_is_compiled_at_the_precision_the_flags_choose(trained, tmp_path, monkeypatch, native, requested,
                                                                expected):
    pt, _ = trained
    xml = tmp_path / "barn.xml"
    export(pt, "openvino", out=xml, parity=False, log=lambda *a: None)
    monkeypatch.setattr(cpu, "has_native_bf16", lambda flags=None: native)
    runner = open_file(xml, threads=1, precision=requested)
    assert runner.precision == expected
    assert runner.compiled.get_property("INFERENCE_PRECISION_HINT").to_string() == expected  # what compiled
