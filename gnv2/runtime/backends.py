"""Runners behind ``Detector`` and ``OnnxPredictor``: one ``run(x) -> ndarray`` per file kind.

Every backend takes a float32 (B, 3, S, S) array in [0, 1] and returns the graph's single output: the
raw (B, 4+nc, A) predictions, or (N, 7) detections when the graph ends in NMS. ``meta`` is the export
metadata (see ``gnv2.runtime.metadata``), so callers never guess names, sizes or post-processing.
"""

import copy
import os
from pathlib import Path

import numpy as np
import torch

from gnv2.runtime.metadata import build_metadata, parse_props
from gnv2.runtime.onnxfile import check_file, first_line
from gnv2.utils.checks import check_imgsz
from gnv2.utils.errors import CheckpointError, UserError


def session_options(threads=None, profile_prefix=None, spin=True):
    """Full graph optimisation, one inter-op thread (the graph is a chain), ``threads`` intra-op threads.

    ``spin=False`` makes idle intra-op threads sleep instead of spinning: sessions timed in turn (bench,
    the grid's latency) would otherwise burn the cores the running one needs (3-6x slower on 2 cores).
    """
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.intra_op_num_threads = int(threads or 0)
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3  # errors only: ORT's warnings about unused initializers are noise here
    if not spin:
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    if profile_prefix:
        opts.enable_profiling = True
        opts.profile_file_prefix = str(profile_prefix)
    return opts


def default_providers():
    import onnxruntime as ort

    available = ort.get_available_providers()
    return [p for p in ("CUDAExecutionProvider", "CPUExecutionProvider") if p in available]


def make_session(path, threads=None, providers=None, profile_prefix=None, spin=True):
    """An onnxruntime session; a corrupt, truncated or non-ONNX file becomes one CheckpointError line."""
    import onnxruntime as ort

    path = check_file(path, "ONNX")
    try:
        return ort.InferenceSession(str(path), sess_options=session_options(threads, profile_prefix, spin),
                                    providers=providers or default_providers())
    except Exception as e:  # InvalidProtobuf, Fail, InvalidGraph: all mean "this file is unusable"
        raise CheckpointError(f"{path}: not a loadable ONNX model (corrupt or truncated?): {first_line(e)}") from None


def check_output_shape(shape, meta, path):
    """A detector's output: (B, 4+nc, anchors), or (N, 7) detections after in-graph NMS; True when it is.

    Symbolic (named) dimensions pass; a graph of some other model is refused in one line before its
    output reaches the decoder, where it would fail as a shape error deep inside NMS.
    """
    nc = len(meta["names"])
    expected = (None, 7) if meta.get("nms") else (None, 4 + nc, None)
    shape = list(shape)
    if len(shape) == len(expected) and all(e is None or not isinstance(d, int) or d == e
                                           for d, e in zip(shape, expected)):
        return True
    want = "(N, 7) detections" if meta.get("nms") else f"(batch, 4+nc = {4 + nc}, anchors)"
    raise CheckpointError(f"{path}: output shape {tuple(shape)} is not a gnv2 detector's {want} for its "
                          f"{nc} classes; export the model with `gnv2 export`")


def resolve_imgsz(requested, meta, path):
    """The input size to feed: the export's (or a checkpoint's) by default; ``requested`` only where the
    graph takes any size, and then a multiple of its largest stride."""
    if requested is None:
        return int(meta["imgsz"][0])
    size = check_imgsz(requested, max(int(s) for s in meta["stride"]))
    fixed = int(meta["imgsz"][0])
    if not meta.get("dynamic") and size != fixed:
        raise UserError(f"--imgsz {size}: {path} was exported for fixed {fixed}x{fixed} inputs; leave --imgsz out, "
                        f"or re-export with `gnv2 export --dynamic` (or `--imgsz {size}`)")
    return size


def input_array(x, fixed_size, path):
    """``x`` as contiguous float32, refused in one line when the graph takes only ``fixed_size`` (H, W) inputs."""
    x = np.ascontiguousarray(x, dtype=np.float32)
    if fixed_size is not None and tuple(x.shape[2:]) != tuple(fixed_size):
        raise UserError(f"{path}: exported for fixed {fixed_size[0]}x{fixed_size[1]} inputs, got "
                        f"{x.shape[2]}x{x.shape[3]}; leave --imgsz out (the export's size is used) or re-export "
                        f"with `gnv2 export --dynamic`")
    return x


class OnnxBackend:
    """An onnxruntime session over a gnv2 ONNX export, loaded once."""

    def __init__(self, path, threads=None, providers=None, spin=True):
        self.path = Path(path)
        self.session = make_session(path, threads, providers, spin=spin)
        props = self.session.get_modelmeta().custom_metadata_map
        self.meta = parse_props(props, self.path)
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        self.fixed_batch = inp.shape[0] if isinstance(inp.shape[0], int) else None
        image_input = len(inp.shape) == 4  # (N, 3, H, W); a graph fed other tensors has no image size to check
        self.fixed_size = (tuple(inp.shape[2:]) if image_input and all(isinstance(s, int) for s in inp.shape[2:])
                           else None)
        output = self.session.get_outputs()[0]
        self.output_name = output.name
        fixed = self.fixed_size
        if fixed is not None and (self.meta.get("dynamic") or list(fixed) != list(self.meta["imgsz"])):
            raise CheckpointError(f"{self.path}: its metadata (imgsz {self.meta['imgsz']}, dynamic "
                                  f"{bool(self.meta.get('dynamic'))}) does not match the graph's fixed "
                                  f"{fixed[0]}x{fixed[1]} input; re-export it with `gnv2 export`")
        check_output_shape(output.shape, self.meta, self.path)

    def run(self, x):
        x = input_array(x, self.fixed_size, self.path)
        if self.fixed_batch is None or self.fixed_batch == len(x):
            out = self.session.run([self.output_name], {self.input_name: x})[0]
        else:
            out = self.run_in_chunks(x)
        check_output_shape(out.shape, self.meta, self.path)
        return out

    def run_in_chunks(self, x):
        """A fixed-batch graph fed a different batch: run it chunk by chunk (the last one padded)."""
        n, outs = self.fixed_batch, []
        for start in range(0, len(x), n):
            chunk = x[start:start + n]
            pad = n - len(chunk)
            if pad:
                chunk = np.concatenate([chunk, np.zeros((pad, *chunk.shape[1:]), chunk.dtype)])
            out = self.session.run([self.output_name], {self.input_name: chunk})[0]
            if self.meta.get("nms"):
                out = out[out[:, 0] < n - pad]
                out[:, 0] += start
            else:
                out = out[:n - pad]
            outs.append(out)
        return np.concatenate(outs)


def deploy_copy(model):
    """An FP32, eval-mode, BN-fused copy: what an exported graph computes (the caller's model is untouched)."""
    model = copy.deepcopy(model).float().eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model.fuse()


class TorchBackend:
    """A gnv2 model run by PyTorch (fused, eval), so ``predict`` treats weights and exports alike."""

    def __init__(self, loaded, imgsz, threads=None):
        self.path = loaded.path
        self.meta = build_metadata(loaded.model, imgsz, "torch", batch=1, dynamic=True, conf=loaded.conf)
        self.model = deploy_copy(loaded.model)
        if threads:
            torch.set_num_threads(int(threads))

    def run(self, x):
        with torch.no_grad():
            return self.model(torch_frame(x)).numpy()


def torch_frame(x):
    """A (B, 3, H, W) numpy or torch batch as the FP32 channels-last tensor a torch model on the CPU runs.

    Channels-last because every activation follows the input's layout (the weights stay as they are) and
    oneDNN's CPU convs ran 16-32% faster on it at batch 1, 320-640 px, for yolov8n/s and GNV2 on an AMD EPYC
    (Zen 5). The torch backend and ``gnv2 bench``'s torch row both run through here.
    """
    x = x if isinstance(x, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(x))
    return x.float().contiguous(memory_format=torch.channels_last)


def cpu_threads():
    """Cores this process may use (respects taskset/cgroups affinity where the OS reports it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


class OnnxPredictor:
    """Callable (B, 3, S, S) float tensor -> (B, 4+nc, A) tensor over a raw gnv2 ONNX export.

    What ``gnv2 val --weights model.onnx`` scores with; exports with in-graph NMS are refused because
    their output is already thresholded and cannot be scored at the validation threshold.
    """

    def __init__(self, path, threads=None, providers=None, backend=None):
        """``backend``: an opened runner of the same interface (an OpenVINO IR's); default ONNX Runtime."""
        self.backend = backend or OnnxBackend(path, threads=threads, providers=providers)
        meta = self.backend.meta
        if meta.get("nms"):
            raise UserError(f"{path}: exported with --nms (its output is final detections); validate an export "
                            f"without --nms")
        self.meta = meta
        self.names = list(meta["names"])
        self.imgsz = int(meta["imgsz"][0])
        self.stride = [int(s) for s in meta["stride"]]
        self.end2end = bool(meta.get("end2end"))

    def __call__(self, x):
        device = x.device if isinstance(x, torch.Tensor) else torch.device("cpu")
        arr = x.detach().float().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, np.float32)
        return torch.from_numpy(self.backend.run(arr)).to(device)
