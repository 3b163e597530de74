"""The runner of a serialised TensorRT engine (what ``Detector("model.engine")`` loads).

Only usable with tensorrt installed and a CUDA GPU; ``require_tensorrt`` says which is missing in one line
(exit code 3), so neither ``gnv2 export --format engine`` nor a Detector starts work it cannot finish.
"""

from pathlib import Path

import numpy as np

from gnv2.runtime.metadata import read_sidecar
from gnv2.utils.errors import CheckpointError, UnsupportedError


def require_tensorrt():
    """The tensorrt module, or UnsupportedError naming what is missing."""
    try:
        import tensorrt as trt
    except ImportError:
        raise UnsupportedError("--format engine needs NVIDIA TensorRT (the `tensorrt` Python package) and a CUDA "
                               "GPU; tensorrt is not installed here. Export --format onnx-fp16/onnx-int8 instead, "
                               "or build the engine on the target device") from None
    import torch

    if not torch.cuda.is_available():
        raise UnsupportedError("--format engine needs a CUDA GPU and none is visible to PyTorch on this machine")
    return trt


class EngineBackend:
    """Runs a serialised engine with torch CUDA tensors as I/O buffers (TensorRT >= 8.5 tensor API)."""

    def __init__(self, path):
        import torch

        trt = require_tensorrt()
        self.path = Path(path)
        self.meta = read_sidecar(self.path)
        runtime = trt.Runtime(trt.Logger(trt.Logger.WARNING))
        self.engine = runtime.deserialize_cuda_engine(self.path.read_bytes())
        if self.engine is None:
            raise CheckpointError(f"{path}: not a loadable TensorRT engine (corrupt, or built by another TensorRT "
                                  f"version / GPU)")
        self.context = self.engine.create_execution_context()
        names = [self.engine.get_tensor_name(i) for i in range(self.engine.num_io_tensors)]
        is_input = [self.engine.get_tensor_mode(n) == trt.TensorIOMode.INPUT for n in names]
        self.input_name = next(n for n, i in zip(names, is_input) if i)
        self.output_name = next(n for n, i in zip(names, is_input) if not i)
        half = self.engine.get_tensor_dtype(self.output_name) == trt.DataType.HALF
        self.output_dtype = torch.float16 if half else torch.float32
        self.stream = torch.cuda.Stream()

    def run(self, x):
        import torch

        inp = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)).cuda()
        self.context.set_input_shape(self.input_name, tuple(inp.shape))
        shape = tuple(self.context.get_tensor_shape(self.output_name))
        out = torch.empty(shape, dtype=self.output_dtype, device="cuda")
        self.context.set_tensor_address(self.input_name, int(inp.data_ptr()))
        self.context.set_tensor_address(self.output_name, int(out.data_ptr()))
        self.context.execute_async_v3(self.stream.cuda_stream)
        self.stream.synchronize()
        return out.float().cpu().numpy()
