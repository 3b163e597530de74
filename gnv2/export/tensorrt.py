"""TensorRT engines built through the tensorrt Python API (>= 8.5 tensor API); gnv2.runtime.engine runs them.

Only meaningful with tensorrt installed and a CUDA GPU; otherwise ``require_tensorrt`` raises
UnsupportedError (exit code 3) before any work is done. The engine is built from the FP32 ONNX export
(FP16 or INT8 builder flags; INT8 calibrates on the same letterboxed frames as ``onnx-int8``); its
metadata travels in ``<engine>.json`` since an engine has no metadata field.
"""

from pathlib import Path

from gnv2.runtime.detector import preprocess
from gnv2.runtime.engine import require_tensorrt
from gnv2.runtime.metadata import write_sidecar
from gnv2.utils.errors import UnsupportedError
from gnv2.utils.fileio import atomic_write_bytes


def _make_calibrator(trt, frames, imgsz, cache_path):
    import torch

    class LetterboxEntropyCalibrator(trt.IInt8EntropyCalibrator2):
        """TensorRT's INT8 calibrator over the same letterboxed frames as onnx-int8, one per batch."""

        def __init__(self):
            super().__init__()
            self.i, self.buffer = 0, None

        def get_batch_size(self):
            return 1

        def get_batch(self, names):
            if self.i >= len(frames):
                return None
            x, _ = preprocess([frames[self.i]], imgsz)
            self.i += 1
            self.buffer = x.cuda().contiguous()
            return [int(self.buffer.data_ptr())]

        def read_calibration_cache(self):
            return Path(cache_path).read_bytes() if Path(cache_path).is_file() else None

        def write_calibration_cache(self, cache):
            atomic_write_bytes(cache_path, bytes(cache))

    return LetterboxEntropyCalibrator()


def build_engine(onnx_path, dst, meta, imgsz, batch=1, dynamic=False, int8=False, frames=None, workspace_gb=4):
    """Parse the ONNX export and serialise an FP16 (or INT8) engine to ``dst``; writes the sidecar too."""
    trt = require_tensorrt()
    if meta.get("nms"):
        raise UnsupportedError("--format engine with --nms is not supported: export the raw engine; Detector runs "
                               "NMS on its output")
    logger = trt.Logger(trt.Logger.WARNING)
    builder = trt.Builder(logger)
    explicit_batch = int(trt.__version__.split(".")[0]) < 10  # TensorRT 10 is explicit-batch only
    flags = 1 << int(trt.NetworkDefinitionCreationFlag.EXPLICIT_BATCH) if explicit_batch else 0
    network = builder.create_network(flags)
    parser = trt.OnnxParser(network, logger)
    if not parser.parse(Path(onnx_path).read_bytes()):
        errors = "; ".join(str(parser.get_error(i)) for i in range(parser.num_errors))
        raise UnsupportedError(f"{onnx_path}: TensorRT cannot parse the ONNX graph: {errors}")
    config = builder.create_builder_config()
    config.set_memory_pool_limit(trt.MemoryPoolType.WORKSPACE, int(workspace_gb) << 30)
    if dynamic:
        profile = builder.create_optimization_profile()
        name = network.get_input(0).name
        s = int(imgsz)
        profile.set_shape(name, (1, 3, 32, 32), (batch, 3, s, s), (max(batch, 8), 3, s * 2, s * 2))
        config.add_optimization_profile(profile)
    if getattr(builder, "platform_has_fast_fp16", True):  # the property is deprecated in TensorRT 10
        config.set_flag(trt.BuilderFlag.FP16)
    if int8:
        config.set_flag(trt.BuilderFlag.INT8)
        config.int8_calibrator = _make_calibrator(trt, frames, imgsz, str(dst) + ".calib")
    serialized = builder.build_serialized_network(network, config)
    if serialized is None:
        raise UnsupportedError(f"TensorRT failed to build an engine from {onnx_path} (see its log above)")
    atomic_write_bytes(dst, bytes(serialized))
    write_sidecar(dst, meta)
    return Path(dst)
