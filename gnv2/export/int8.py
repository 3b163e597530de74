"""INT8 ONNX: onnxruntime static quantization (QDQ), calibrated on letterboxed frames of the user's data.

QDQ keeps the graph readable by every runtime (TensorRT reads the same Q/DQ pairs). Weights are
per-channel symmetric INT8, activations UINT8 with MinMax ranges from the calibration frames. The head's
decode tail and last branch convs stay FP32 (``gnv2.export.precision``): they hold the DFL logits and the
pixel arithmetic, are tiny, and carry most of the accuracy loss when quantized.
"""

import tempfile
from pathlib import Path

from tqdm import tqdm

from gnv2.export.images import sample_frames
from gnv2.export.onnx import INPUT_NAME
from gnv2.export.precision import full_precision_nodes
from gnv2.runtime.detector import preprocess
from gnv2.runtime.metadata import set_onnx_metadata
from gnv2.runtime.onnxfile import load_onnx_proto, write_onnx

DEFAULT_CALIB = 300


class LetterboxCalibrationReader:
    """Feeds calibration frames one at a time, letterboxed exactly as the runtime will feed them."""

    def __init__(self, frames, imgsz, input_name=INPUT_NAME, progress=True):
        self.frames, self.imgsz, self.input_name = frames, int(imgsz), input_name
        self.bar = tqdm(total=len(frames), desc="int8 calibration", leave=False, disable=not progress)
        self.i = 0

    def get_next(self):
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


def quantize_int8(src, dst, model, meta, frames, imgsz, keep_head_fp32=True, progress=True):
    """Write the static-QDQ INT8 version of the FP32 export ``src`` to ``dst``; returns ``dst``."""
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    proto = load_onnx_proto(src)
    exclude = full_precision_nodes(proto, model, last_convs=keep_head_fp32)
    reader = LetterboxCalibrationReader(frames, imgsz, proto.graph.input[0].name, progress)
    with tempfile.TemporaryDirectory(prefix="gnv2_int8_") as tmp:
        shaped, out = Path(tmp) / "shaped.onnx", Path(tmp) / "int8.onnx"
        # ONNX shape inference only: onnxslim already optimised the graph, node names must survive for
        # `exclude`, and symbolic inference gives up on in-graph NMS's data-dependent shapes
        quant_pre_process(str(src), str(shaped), skip_optimization=True, skip_symbolic_shape=True)
        quantize_static(
            str(shaped), str(out), reader, quant_format=QuantFormat.QDQ, per_channel=True,
            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
            nodes_to_exclude=exclude, calibrate_method=CalibrationMethod.MinMax,
            extra_options={"WeightSymmetric": True, "ActivationSymmetric": False},
        )
        quantized = load_onnx_proto(out)
    set_onnx_metadata(quantized, meta)
    write_onnx(quantized, dst)
    return dst
