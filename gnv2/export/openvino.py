"""OpenVINO IR (``model.xml`` + ``model.bin``): FP32 weights, gnv2's metadata in ``rt_info``, INT8 through NNCF.

The IR is converted from the FP32 ONNX export, not traced again from the torch module, because it runs
faster: OpenVINO's torch frontend keeps the head's anchor arithmetic (Range/ShapeOf/Broadcast/Gather, about
150 ops more on YOLOv8s and 260 on GNV2) that onnxslim folded into constants. Interleaved on a 2-core
Sapphire Rapids at 320 (benchmarks/openvino_ir.py), the torch-built IR took 1.03-1.05x (YOLOv8s) and
1.13-1.16x (GNV2) the ONNX-built one's time in FP32, 1.06-1.11x and 1.24x in BF16. The ONNX path also
keeps the node names ``gnv2.export.precision`` knows, so the INT8 IR can keep float the nodes the ONNX INT8
export keeps (the DFL/decode tail always; the last conv of every head branch with ``keep_head_fp32``); it
also keeps GhostNetV2's 1xk / kx1 depthwise convs float (``directional_depthwise``). Weights stay FP32 in the
file (``compress_to_fp16=False``): the precision a runtime computes in belongs to the CPU it runs on,
chosen when the IR is compiled (``runtime.openvino_backend``). Hard-sigmoid gates (GhostNetV2's SE) are
rewritten as a multiply, an add and a clamp (``fusable_hardsigmoids``), which the CPU plugin fuses into the
conv before them.

The files are ``<name>.xml`` and ``<name>.bin`` side by side, not the reference's ``*_openvino_model/``
folder: one path names the model (the format table dispatches on its ``.xml`` suffix), and it is the
layout ``openvino.Core.read_model`` takes. Both are written under temporary names and renamed, ``.bin``
first, so a crash never leaves an ``.xml`` that points at half a ``.bin``.

INT8: NNCF post-training quantization (MIXED preset: symmetric per-channel weights, asymmetric
activations, as the ONNX INT8 export), calibrated on letterboxed frames of the user's data, with the
activations' ranges their minimum and maximum over the frames (as the ONNX INT8 export's MinMax
calibration), not NNCF's default of averaged per-frame extremes: trained on synth at 160 px and scored on 360
held-out synth images, the default moved mAP50 by -1.4 / -0.6 / +1.2 pt from FP32 (GNV2 distilled, GNV2,
YOLOv8s), MinMax by +0.2 / +0.2 / +0.2 (AMD EPYC, Zen 5). On CPUs without
VNNI the 16-bit pair sums of ``vpmaddubsw`` saturate, so NNCF's overflow fix (7-bit weights) is enabled
there and nowhere else. Accuracy-aware quantization (``accuracy_aware=``) reverts the layers that cost most
until the INT8 outputs are within that drop of the FP32 IR's on the frames; off unless asked.
"""

import contextlib
import json
import logging
import os
import tempfile
from pathlib import Path

import numpy as np

from gnv2.export.precision import full_precision_nodes
from gnv2.runtime.detector import preprocess
from gnv2.runtime.onnxfile import first_line, load_onnx_proto
from gnv2.runtime.openvino_backend import RT_INFO_KEY, compile_ir, import_openvino
from gnv2.utils.cpu import cpu_flags
from gnv2.utils.errors import UserError, WriteError
from gnv2.utils.fileio import make_dirs

VNNI_FLAGS = frozenset({"avx512_vnni", "avx_vnni", "amx_int8"})
# BF16 inference (8-bit mantissa) is judged by mAP, not by raw outputs; its parity report passes within these:
BF16_SCORE_TOL = 0.02  # absolute, on class scores in [0, 1]
BF16_BOX_TOL = 0.02  # box coordinates, as a fraction of the image side (about 1 px at 96 in the tests)


def import_nncf():
    import_openvino()  # the same telemetry opt-out: NNCF reports through openvino_telemetry
    try:
        import nncf
    except ImportError:
        raise UserError("NNCF is not installed (needed for an INT8 OpenVINO export): pip install gnv2[openvino]") \
            from None
    return nncf


def has_vnni(flags=None):
    """True where the CPU has 8-bit dot products (VNNI/AMX): there 8-bit weights cannot overflow."""
    flags = cpu_flags() if flags is None else frozenset(flags)
    return bool(flags & VNNI_FLAGS)


def set_metadata(model, meta):
    """Store ``meta`` in ``model``'s rt_info under ``gnv2`` (JSON strings: lists and None survive)."""
    for key, value in meta.items():
        model.set_rt_info(json.dumps(value), [RT_INFO_KEY, key])
    return model


def as_input(frame, imgsz):
    """A calibration frame as the IR's float32 (1, 3, S, S) input: given letterboxed, or a BGR image."""
    arr = np.asarray(frame)
    if arr.ndim == 4:
        return np.ascontiguousarray(arr, dtype=np.float32)
    return preprocess([arr], imgsz)[0].numpy()


def ignored_scope(nncf, fp32_onnx, deploy, model, last_convs=True):
    """The head's decode tail and (``last_convs``) its last branch convs, the ONNX INT8 export's FP32 nodes, and
    the directional depthwise convs (``directional_depthwise``), as an IgnoredScope.

    OpenVINO's ONNX reader names each op after its ONNX node and splits a biased Conv into
    ``NAME/WithoutBiases`` (the Convolution) and ``NAME`` (the bias Add): both are kept float.
    """
    keep = set(full_precision_nodes(load_onnx_proto(fp32_onnx), deploy, last_convs=last_convs))
    names = [op.get_friendly_name() for op in model.get_ops()]
    head = [n for n in names if n in keep or n.rsplit("/", 1)[0] in keep]
    return nncf.IgnoredScope(names=head + directional_depthwise(model), validate=False)


def directional_depthwise(model):
    """Names of the IR's depthwise convs with a 1xk or kx1 kernel (GhostNetV2's DFC gates), left float in INT8.

    oneDNN runs an INT8 depthwise conv on its brgemm kernel only for square kernels; the 1x5 and 5x1 ones fall
    to its older jit kernel. Timed per layer on GNV2 at 320 (OpenVINO 2026.5, AMD EPYC Zen 5, 2 threads): the
    ten 5x1 convs took 0.86 ms in INT8 against 0.51 ms in BF16, the ten 1x5 ones 0.45 against 0.15 ms (the 3x3
    and 5x5 depthwise convs are quicker in BF16 too, but leaving those float as well made the model slower).
    GNV2's INT8 IR with them float, against all of them quantized, 150 shuffled rounds, two runs: BF16 rest
    0.93-0.97x at 320 and 0.95x at 640; FP32 rest (a CPU without BF16) 0.98-0.99x at 320, 1.01x at 640.
    """
    names = []
    for op in model.get_ops():
        if op.get_type_name() == "GroupConvolution":
            kh, kw = list(op.input_value(1).get_partial_shape().to_shape())[-2:]
            if (kh == 1) != (kw == 1):
                names.append(op.get_friendly_name())
    return names


@contextlib.contextmanager
def quiet_nncf():
    """NNCF's INFO lines (one per op it leaves alone) off for the call; its progress bars stay."""
    logger = logging.getLogger("nncf")
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(level)


def output_fidelity(compiled_fp32, frames):
    """NNCF's validation function for accuracy-aware quantization: 1 - the mean output error against the FP32
    IR (gnv2.export.int8.output_error: scores and GIoU of the boxes that matter), so no labels are needed."""
    from gnv2.export.int8 import output_error

    refs = {id(x): compiled_fp32(x)[0] for x in frames}  # NNCF hands back the same arrays, maybe a subset

    def validate(compiled, items):
        items = list(items)
        outs = [compiled(x)[0] for x in items]
        return 1.0 - output_error(np.concatenate([refs[id(x)] for x in items]), np.concatenate(outs)), None

    return validate


def quantize(model, fp32_onnx, deploy, inputs, accuracy_aware=None, flags=None, log=print, keep_head_fp32=False):
    """The NNCF INT8 version of the FP32 IR ``model``, calibrated on ``inputs`` ((1, 3, S, S) arrays); the
    head's last branch convs are quantized too unless ``keep_head_fp32`` (``--keep-head-float``)."""
    nncf = import_nncf()
    from nncf.quantization.advanced_parameters import AdvancedQuantizationParameters, OverflowFix
    from nncf.quantization.range_estimator import RangeEstimatorParametersSet

    vnni = has_vnni(flags)
    params = dict(
        preset=nncf.QuantizationPreset.MIXED, subset_size=len(inputs),
        ignored_scope=ignored_scope(nncf, fp32_onnx, deploy, model, last_convs=keep_head_fp32),
        advanced_parameters=AdvancedQuantizationParameters(
            overflow_fix=OverflowFix.DISABLE if vnni else OverflowFix.ENABLE,
            activations_range_estimator_params=RangeEstimatorParametersSet.MINMAX),
    )
    directional = len(directional_depthwise(model))
    log(f"openvino int8: NNCF on {len(inputs)} frames, {len(params['ignored_scope'].names) - directional} head "
        f"nodes and {directional} 1xk/kx1 depthwise convs kept float, activation ranges min-max, overflow fix "
        f"{'off (CPU has VNNI)' if vnni else 'on (7-bit weights: CPU lacks VNNI)'}")
    dataset = nncf.Dataset(inputs)
    with quiet_nncf():
        if not accuracy_aware:
            return nncf.quantize(model, dataset, **params)
        validate = output_fidelity(compile_ir(import_openvino().Core(), model, precision="f32"), inputs)
        params["advanced_quantization_parameters"] = params.pop("advanced_parameters")
        return nncf.quantize_with_accuracy_control(model, dataset, dataset, validate, max_drop=float(accuracy_aware),
                                                   **params)


def fusable_hardsigmoids(model) -> int:
    """Rewrite every HardSigmoid of ``model`` (an ``ov.Model``, in place) as ``clamp(alpha * x + beta, 0, 1)``;
    how many.

    The CPU plugin runs HardSigmoid on its reference kernel with a layout reorder on each side (three nodes
    per SE gate: five gates in GhostNetV2), and fuses the multiply, add and clamp into the 1x1 conv before
    them. Interleaved A/B of GNV2's INT8 IR with and without it (AMD EPYC, Zen 5, 2 threads): at 320 with a
    BF16 rest 1.2% faster (150 rounds; the same graph written in torch, 1.2-2.9% in four 60-round runs), with
    an FP32 one -1.6 / +0.3%; at 640 within 0.5%. Done here, not in the ONNX file: ONNX Runtime fuses
    HardSigmoid into its conv itself (written as Mul/Add/Clip there it ran 10 more nodes), and OpenCV 4.5/4.6
    read Clip only with attribute bounds."""
    import openvino.opset13 as ops

    gates = [op for op in model.get_ordered_ops() if op.get_type_name() == "HardSigmoid"]
    for gate in gates:
        x, alpha, beta = (gate.input_value(i) for i in range(3))
        name = gate.get_friendly_name()
        scaled = ops.add(ops.multiply(x, alpha, name=f"{name}/scale"), beta, name=f"{name}/shift")
        clamped = ops.clamp(scaled, 0.0, 1.0, name=name)
        gate.output(0).replace(clamped.output(0))
    return len(gates)


def float_gates(model) -> int:
    """Drop NNCF's FakeQuantize between a Sigmoid gate and the Multiply it feeds (``model``, in place): how many.

    NNCF quantizes both inputs of an activation-times-activation Multiply, so each DFC gate (GhostNetV2's
    full-map sigmoid) and CBAM's ended in a FakeQuantize that the CPU plugin fused into the conv before it as
    a second post-op after the sigmoid. Without it the gate reaches the Multiply in float (its product is
    still quantized for the next conv), one rounding fewer. An edit after NNCF (plain or accuracy-aware) because
    its ignored scope drops all of a node's input quantizers: with the Multiply ignored, the Ghost concat went
    BF16 and a requantizing node appeared before each cheap conv. Interleaved A/B of GNV2's INT8 IR with and
    without it (AMD EPYC, Zen 5, 2 threads): at 320 0.980 / 0.985x with a BF16 rest (60 / 100 rounds) and
    0.992x with an FP32 rest; at 640 0.984 / 0.982x."""
    gates = []
    for fq in model.get_ordered_ops():
        if fq.get_type_name() != "FakeQuantize" or fq.input_value(0).get_node().get_type_name() != "Sigmoid":
            continue
        users = list(fq.output(0).get_target_inputs())
        if users and all(u.get_node().get_type_name() == "Multiply" for u in users):
            gates.append((fq.input_value(0), users))
    for gate, users in gates:
        for user in users:
            user.replace_source_output(gate)
    return len(gates)


def save_ir(model, out):
    """``ov.save_model`` into a temp folder beside ``out``, fsync, then rename ``.bin`` and ``.xml`` into place."""
    ov = import_openvino()
    out = Path(out)
    make_dirs(out.parent)
    try:
        with tempfile.TemporaryDirectory(prefix=f".{out.stem}.", suffix=".tmp", dir=out.parent) as tmp:
            staged = Path(tmp) / out.name
            ov.save_model(model, str(staged), compress_to_fp16=False)
            for path in (staged.with_suffix(".bin"), staged):  # on disk before either name points at it
                fd = os.open(path, os.O_RDONLY)
                os.fsync(fd)
                os.close(fd)
            os.replace(staged.with_suffix(".bin"), out.with_suffix(".bin"))
            os.replace(staged, out)
    except OSError as e:
        raise WriteError(out, e) from None
    except RuntimeError as e:  # openvino reports a failed write as RuntimeError
        raise WriteError(out, first_line(e)) from None
    return out


def write_openvino(fp32_onnx, out, deploy, meta, imgsz, int8=False, frames=None, log=print, accuracy_aware=None,
                   flags=None, keep_head_fp32=False):
    """Write the OpenVINO IR of the FP32 ONNX export ``fp32_onnx`` to ``out`` (``.xml``; ``.bin`` beside it).

    ``deploy``: the fused FP32 torch model the ONNX was traced from (names its head nodes for INT8).
    ``int8``: NNCF post-training quantization calibrated on ``frames`` (BGR images or letterboxed
    (1, 3, S, S) arrays). ``accuracy_aware``: a maximum drop of output fidelity (e.g. 0.01) to run NNCF's
    accuracy-aware quantization instead; None (default) is plain PTQ. ``flags``: CPU flags (tests).
    ``keep_head_fp32``: INT8 keeps the head's last branch convs float, as the ONNX INT8 export does. Off by
    default, as in the reference's NNCF export: OpenVINO quantizes a conv's inputs and weights and hands its
    sum on in float (the DFL after it stays float), so the logits take no INT8 steps. Measured on the distilled
    GNV2 / GNV2 / YOLOv8s of ``benchmarks/compress.py --quick`` (``benchmarks/int8_accuracy.py``, 360 held-out
    synth images, 128 coco256 photos; AMD EPYC Zen 5; the DFC gates' convs still quantized then): mAP50
    against the FP32 IR +0.3 / +0.2 / +0.2 pt with the convs quantized, +0.2 / +0.2 / +0.2 with them float,
    boxes kept 99.1 / 98.4 / 99.8% against 98.9 / 98.4 / 99.7%; YOLOv8s at 640 with an FP32 rest (a CPU
    without BF16) 1.010x the reference's INT8 IR against 1.024x with them float (150 shuffled rounds; equal at
    320 and with a BF16 rest).
    """
    ov = import_openvino()
    out = Path(out)
    if out.suffix.lower() != ".xml":
        raise UserError(f"{out}: an OpenVINO IR is written as NAME.xml (with NAME.bin beside it)")
    model = ov.convert_model(str(fp32_onnx))
    fusable_hardsigmoids(model)
    if int8:
        if not frames:
            raise UserError("--int8 OpenVINO export needs calibration frames (give --data)")
        inputs = [as_input(f, imgsz) for f in frames]
        model = quantize(model, fp32_onnx, deploy, inputs, accuracy_aware, flags, log, keep_head_fp32)
        float_gates(model)
    set_metadata(model, meta)
    return save_ir(model, out)
