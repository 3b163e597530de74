"""Where a ``Detector`` runs: ``device`` and ``half`` checked against the model file before it is opened.

A ``.pt`` runs in PyTorch on ``device`` (default: the CPU, as before; CUDA with ``half`` where there is
one); an ``.onnx`` on onnxruntime's CUDA provider for a CUDA device and on its CPU provider for ``cpu``
(default: CUDA when onnxruntime has it);
a TensorRT ``.engine`` on its GPU. FP16 (``half``) is a PyTorch-on-CUDA option only: PyTorch's CPU FP16
convolutions are no speed-up (yolov8n at 320, one thread, torch 2.14 on a Sapphire Rapids Xeon: 41.6 ms
FP16 against 34.9 ms FP32, CPU time, best of 5, interleaved), so ``half`` on the CPU is refused in one line that
says what to use instead; an export runs in the precision it was written in (``--format onnx-fp16``).
"""

from pathlib import Path

import numpy as np
import torch

from gnv2.utils.checks import check_device
from gnv2.utils.errors import UnsupportedError, UserError


def torch_device(path, device=None, half=False):
    """The torch device string a ``.pt`` runs on (``cpu`` by default) after checking ``half`` may go with it."""
    device = check_device(device) or ("cuda" if half and torch.cuda.is_available() else "cpu")
    if half and not device.startswith("cuda"):
        raise UnsupportedError(f"--half: FP16 inference of {Path(path).name} needs a CUDA device (this run is on "
                               f"{device}); on a CPU leave --half out, or run an FP16 export "
                               f"(`gnv2 export --format onnx-fp16`)")
    return device


def onnx_providers(path, device=None, half=False):
    """onnxruntime providers for ``device`` (None: onnxruntime's default choice); ``half`` is refused."""
    if half:
        raise UserError(f"--half: {Path(path).name} runs in the precision it was exported in; for FP16 export "
                        f"the .pt with `gnv2 export --format onnx-fp16`, or leave --half out")
    device = check_device(device)
    if device is None:
        return None
    if device == "cpu":
        return ["CPUExecutionProvider"]
    import onnxruntime as ort

    if "CUDAExecutionProvider" not in ort.get_available_providers():
        raise UnsupportedError(f"--device {device}: this onnxruntime has no CUDA provider (install "
                               f"onnxruntime-gpu), or use --device cpu")
    index = device.partition(":")[2] or "0"
    return [("CUDAExecutionProvider", {"device_id": int(index)}), "CPUExecutionProvider"]


def check_engine(path, device=None, half=False):
    """A TensorRT engine runs on its GPU at the precision it was built with: ``cpu`` and ``half`` are refused."""
    if half:
        raise UserError(f"--half: {Path(path).name} runs in the precision its engine was built with; leave --half out")
    if check_device(device) == "cpu":
        raise UserError(f"--device cpu: {Path(path).name} is a TensorRT engine, which runs on a GPU only")


def check_placement(path, device=None, half=False, providers=None):
    """(onnxruntime providers, torch device or None): where ``path`` will run, checked before it is opened.

    Explicit onnxruntime ``providers`` win over ``device`` for an .onnx; a .pt gets its torch device (run
    it through ``place``); other kinds (OpenVINO, ...) run where their runner puts them."""
    suffix = Path(str(path)).suffix.lower()
    if suffix == ".pt":
        return providers, torch_device(path, device, half)
    if suffix == ".engine":
        check_engine(path, device, half)
    elif suffix == ".onnx":
        return providers or onnx_providers(path, device, half), None
    elif half:
        raise UserError(f"--half: {Path(path).name} runs in the precision it was exported in; leave --half out")
    return providers, None


def place(backend, device=None, half=False):
    """``backend`` (a runner of ``open_backend``) running on torch ``device``, in FP16 with ``half``: a .pt's
    PyTorch model is moved there; on the CPU in FP32 (the default) it is returned as it is."""
    if device is None or (device == "cpu" and not half) or not hasattr(backend, "model"):
        return backend
    return TorchOnDevice(backend, device, half)


class TorchOnDevice:
    """A PyTorch runner whose model lives on a CUDA device (optionally FP16): float32 arrays in and out as
    every runner's, everything else (meta, card, path) the wrapped runner's."""

    def __init__(self, backend, device, half):
        self.inner, self.device = backend, torch.device(device)
        self.model = backend.model.to(self.device)
        self.half = bool(half)
        if self.half:
            self.model = self.model.half()

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def run(self, x):
        x = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)).to(self.device)
        with torch.no_grad():
            y = self.model(x.half() if self.half else x)
        return y.float().cpu().numpy()
