"""INT8 ONNX: onnxruntime static quantization (QDQ), calibrated on letterboxed frames of the user's data.

QDQ keeps the graph readable by every runtime (TensorRT reads the same Q/DQ pairs). Weights are
per-channel symmetric INT8, activations UINT8 with MinMax ranges from the calibration frames. The head's
decode tail and last branch convs stay FP32 (``gnv2.export.precision``): they hold the DFL logits and the
pixel arithmetic, are tiny, and carry most of the accuracy loss when quantized.

Weights are 8-bit, or 7-bit (onnxruntime's ``reduce_range``). On x86 CPUs without VNNI, onnxruntime
multiplies UINT8 activations by INT8 weights with ``vpmaddubsw``, whose 16-bit pair sums saturate: a
model that is lossless on one CPU can lose points on another (on an AMD EPYC, AVX2 only, the learning
test's yolov8n lost 1.4 mAP50 points with 8-bit weights and none with 7-bit). ``weight_bits="auto"``
therefore quantizes both ways and keeps the one whose outputs are closer to the FP32 export's on this
CPU, measured on the calibration frames, and says which it kept and by how much.
"""

import tempfile
from pathlib import Path

import numpy as np
import torch
from torchvision.ops import box_iou, generalized_box_iou_loss
from tqdm import tqdm

from gnv2.export.images import sample_frames
from gnv2.export.onnx import INPUT_NAME
from gnv2.export.parity import CONFIDENT
from gnv2.export.precision import full_precision_nodes
from gnv2.runtime.backends import make_session
from gnv2.runtime.detector import preprocess
from gnv2.runtime.metadata import set_onnx_metadata
from gnv2.runtime.onnxfile import load_onnx_proto, write_onnx
from gnv2.utils.boxes import xywh2xyxy

DEFAULT_CALIB = 300
WEIGHT_BITS = ("auto", "8", "7")
FIDELITY_FRAMES = 16  # frames the auto choice compares outputs on


class LetterboxCalibrationReader:
    """Feeds calibration frames one at a time, letterboxed exactly as the runtime will feed them."""

    def __init__(self, frames, imgsz, input_name=INPUT_NAME, progress=True):
        self.frames, self.imgsz, self.input_name, self.progress = frames, int(imgsz), input_name, progress
        self.i = 0

    def get_next(self):
        if self.i == 0:  # a bar per calibration pass (auto weight bits makes two)
            self.bar = tqdm(total=len(self.frames), desc="int8 calibration", leave=False, disable=not self.progress)
        if self.i >= len(self.frames):
            self.bar.close()
            return None
        x, _ = preprocess([self.frames[self.i]], self.imgsz)
        self.i += 1
        self.bar.update(1)
        return {self.input_name: x.numpy()}

    def rewind(self):
        self.i = 0


def calibration_frames(data=None, n=DEFAULT_CALIB):
    """(frames, source): the user's ``--data`` first (calibrate on what you deploy on), else coco256/synthetic."""
    if data is not None:
        frames, source = sample_frames(n, data=data, prefer_shared=False)
        if source != "synthetic":
            return frames, source
    return sample_frames(n)


def output_error(ref, out):
    """How far an INT8 output is from the FP32 one where it matters: on the anchors FP32 scores above
    CONFIDENT (else its 100 best), the mean absolute score error plus the mean GIoU loss of the boxes."""
    ref, out = torch.from_numpy(np.asarray(ref, np.float32)), torch.from_numpy(np.asarray(out, np.float32))
    ref, out = ref.transpose(1, 2).reshape(-1, ref.shape[1]), out.transpose(1, 2).reshape(-1, out.shape[1])
    best = ref[:, 4:].max(1).values
    keep = best > CONFIDENT
    if not keep.any():
        keep = best >= best.topk(min(100, len(best))).values[-1]
    ref, out = ref[keep], out[keep]
    score = (ref[:, 4:] - out[:, 4:]).abs().mean()
    box = generalized_box_iou_loss(xywh2xyxy(out[:, :4]), xywh2xyxy(ref[:, :4]), reduction="mean")
    return float(score + box)


def detections_error(ref, out):
    """The same for graphs ending in NMS (one (n, 7) array per frame): the mean of 1 - the best same-class
    IoU, over every FP32 detection and every INT8 one (a detection with no counterpart counts 1)."""
    total, count = 0.0, 0
    for r, o in zip(ref, out):
        r, o = torch.from_numpy(r[:, 1:]).float(), torch.from_numpy(o[:, 1:]).float()
        for a, b in ((r, o), (o, r)):
            if len(a) and len(b):
                iou = box_iou(a[:, :4], b[:, :4]) * (a[:, None, 5] == b[None, :, 5])
                total += float((1 - iou.max(1).values).sum())
            else:
                total += len(a)
            count += len(a)
    return total / max(count, 1)


def run_onnx(path, batches):
    """Outputs of ``path`` on each batch, on the CPU (the choice is about this CPU's INT8 kernels)."""
    session = make_session(path, providers=["CPUExecutionProvider"])
    name = session.get_inputs()[0].name
    return [session.run(None, {name: x})[0] for x in batches]


def choose_weight_bits(fp32, candidates, frames, imgsz, nms, log):
    """The candidate file ({bits: path}) whose outputs are closest to the FP32 export's on ``frames``."""
    batches = [preprocess([f], imgsz)[0].numpy() for f in frames[:FIDELITY_FRAMES]]
    error = detections_error if nms else (lambda ref, out: output_error(np.concatenate(ref), np.concatenate(out)))
    ref = run_onnx(fp32, batches)
    errors = {bits: error(ref, run_onnx(path, batches)) for bits, path in candidates.items()}
    chosen = min(errors, key=errors.get)
    log("int8 weights: " + ", ".join(f"{b}-bit error {e:.4f}" for b, e in errors.items())
        + f" vs FP32 on {len(batches)} frames on this CPU -> {chosen}-bit")
    return chosen


def quantize_int8(src, dst, deploy, meta, frames, imgsz, keep_head_fp32=True, weight_bits="auto", progress=True,
                  log=print):
    """Write the static-QDQ INT8 version of the FP32 export ``src`` to ``dst``; returns ``dst``.

    ``weight_bits``: "8", "7" (reduce_range) or "auto" (both, the one closer to FP32 on this CPU kept).
    """
    weight_bits = str(weight_bits)
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    proto = load_onnx_proto(src)
    exclude = full_precision_nodes(proto, deploy, last_convs=keep_head_fp32)
    reader = LetterboxCalibrationReader(frames, imgsz, proto.graph.input[0].name, progress)
    with tempfile.TemporaryDirectory(prefix="gnv2_int8_") as tmp:
        shaped = Path(tmp) / "shaped.onnx"
        # ONNX shape inference only: onnxslim already optimised the graph, node names must survive for
        # `exclude`, and symbolic inference gives up on in-graph NMS's data-dependent shapes
        quant_pre_process(str(src), str(shaped), skip_optimization=True, skip_symbolic_shape=True)
        candidates = {}
        for bits in ("8", "7") if weight_bits == "auto" else (weight_bits,):
            candidates[bits] = Path(tmp) / f"int8-w{bits}.onnx"
            quantize_static(
                str(shaped), str(candidates[bits]), reader, quant_format=QuantFormat.QDQ, per_channel=True,
                reduce_range=bits == "7", activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                nodes_to_exclude=exclude, calibrate_method=CalibrationMethod.MinMax,
                extra_options={"WeightSymmetric": True, "ActivationSymmetric": False},
            )
            reader.rewind()
        chosen = weight_bits
        if len(candidates) > 1:
            chosen = choose_weight_bits(src, candidates, frames, imgsz, meta.get("nms"), log)
        quantized = load_onnx_proto(candidates[chosen])
    set_onnx_metadata(quantized, meta)
    write_onnx(quantized, dst)
    return dst
