"""What the OpenVINO IR's graph holds beyond parity: hard-sigmoid gates as a multiply, add and clamp that the CPU
plugin fuses into the conv before them, sigmoid gates reaching their multiply unquantized in INT8, and every
conv of a compiled IR attributed to a model stage by the profiler's per-stage split (through the layers a
renamed fused node took in)."""

import numpy as np
import pytest

pytest.importorskip("openvino", reason="OpenVINO not installed (pip install gnv2[openvino])")

from export_helpers import one_torch_thread_per_module  # noqa: E402,F401 (autouse fixture)
from gnv2.export import openvino as ov_export  # noqa: E402
from gnv2.runtime import openvino_backend as ovb  # noqa: E402
from test_openvino import export_ir, frames, gnv2_ir  # noqa: E402,F401 (fixtures)


def test_hardsigmoid_gates_become_a_fusable_multiply_add_clamp():
    import openvino as ov
    import openvino.opset13 as ops

    x = ops.parameter([1, 4, 1, 501], np.float32, name="x")
    gate = ops.hard_sigmoid(x, np.float32(1 / 6), np.float32(0.5), name="gate")
    model = ov.Model([ops.result(gate)], [x])
    data = np.linspace(-8, 8, 4 * 501, dtype=np.float32).reshape(1, 4, 1, 501)
    core = ov.Core()
    want = ovb.compile_ir(core, model, threads=1)(data)[0]
    assert ov_export.fusable_hardsigmoids(model) == 1
    types = {op.get_type_name() for op in model.get_ordered_ops()}
    assert types >= {"Multiply", "Add", "Clamp"} and "HardSigmoid" not in types
    got = ovb.compile_ir(core, model, threads=1)(data)[0]
    assert float(np.abs(got - want).max()) <= 1e-6
    assert got.min() == 0.0 and got.max() == 1.0  # both flat parts exact


def test_gnv2_ir_carries_its_five_se_gates_as_clamps(gnv2_ir):
    xml, _, _, _ = gnv2_ir
    ops = [op.get_type_name() for op in ovb.import_openvino().Core().read_model(str(xml)).get_ordered_ops()]
    assert "HardSigmoid" not in ops and ops.count("Clamp") == 5  # blocks 3, 4, 9, 10, 11 (parity: test_openvino)


@pytest.fixture(scope="module")
def gnv2_int8_ir(tmp_path_factory, frames):
    return export_ir("gnv2", tmp_path_factory.mktemp("gnv2_int8"), int8=True, frames=frames)


def gate_quantizers(model):
    """The FakeQuantize nodes of ``model`` fed by a Sigmoid."""
    return [op for op in model.get_ordered_ops() if op.get_type_name() == "FakeQuantize"
            and op.input_value(0).get_node().get_type_name() == "Sigmoid"]


def test_a_quantized_sigmoid_gate_reaches_its_multiply_in_float():
    import openvino as ov
    import openvino.opset13 as ops

    x, y = (ops.parameter([1, 8, 4, 4], np.float32, name=n) for n in "xy")
    lo, hi = np.float32(0.0), np.float32(1.0)
    gate = ops.fake_quantize(ops.sigmoid(x), lo, hi, lo, hi, 256)
    logit_q = ops.fake_quantize(ops.sigmoid(y), lo, hi, lo, hi, 256)  # feeds a conv, not a multiply: kept
    conv = ops.convolution(logit_q, np.ones((8, 8, 1, 1), np.float32), [1, 1], [0, 0], [0, 0], [1, 1])
    model = ov.Model([ops.result(ops.multiply(y, gate)), ops.result(conv)], [x, y])
    rng = np.random.default_rng(0)
    a, b = (rng.normal(0, 3, (1, 8, 4, 4)).astype(np.float32) for _ in range(2))
    assert ov_export.float_gates(model) == 1
    assert len(gate_quantizers(model)) == 1  # the conv's input quantizer stays
    got = ovb.compile_ir(ov.Core(), model, threads=1)({"x": a, "y": b})[0]
    np.testing.assert_allclose(got, b / (1 + np.exp(-a)), rtol=1e-5, atol=1e-6)  # no 1/255 steps in the gate


def test_gnv2_int8_ir_keeps_its_sigmoid_gates_float(gnv2_int8_ir):
    """GhostNetV2's DFC gates (and the CBAM gates of the neck) multiply unquantized; their products and the
    convs stay INT8."""
    xml, deploy, _, _ = gnv2_int8_ir
    ir = ovb.import_openvino().Core().read_model(str(xml))
    sigmoids = [op for op in ir.get_ordered_ops() if op.get_type_name() == "Sigmoid"]
    dfc = sum(type(m).__name__ == "DFCAttention" for m in deploy.modules())
    assert dfc > 0 and len([s for s in sigmoids if "/dfc/" in s.get_friendly_name()]) == dfc
    assert not gate_quantizers(ir)
    fq = [op for op in ir.get_ordered_ops() if op.get_type_name() == "FakeQuantize"]
    assert len(fq) > 100


@pytest.mark.parametrize("ir", ["gnv2_ir", "gnv2_int8_ir"])
def test_every_conv_of_the_ir_profiles_in_a_model_stage(ir, request):
    """Fused nodes the CPU plugin renames (GNV2's SE convs take in the gate's multiply as ``Multiply_N``)
    keep their stage through the layers fused into them; only layout changes count as ``layout``."""
    from gnv2.export.bench import layer_stages
    from gnv2.export.stage_profile import node_stage, original_layers

    xml, deploy, _, _ = request.getfixturevalue(ir)
    compiled = ovb.compile_ir(ovb.import_openvino().Core(), str(xml), threads=1)
    fused_from, stages = original_layers(compiled), layer_stages(deploy)
    convs = [op.get_friendly_name() for op in compiled.get_runtime_model().get_ordered_ops()
             if str(op.get_rt_info()["layerType"].astype(str)) == "Convolution"]
    assert len(convs) > 100
    assert {node_stage(name, fused_from, stages) for name in convs} == {"backbone", "neck", "head"}
