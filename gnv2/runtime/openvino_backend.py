"""Runs a gnv2 OpenVINO IR (``.xml`` + ``.bin``) on the CPU, with its metadata read from the IR's ``rt_info``.

The precision a runtime computes in belongs to the CPU, not to the file: the FP32 IR is compiled with
INFERENCE_PRECISION_HINT ``bf16`` where the CPU has BF16 in hardware (AMX or AVX-512-BF16;
``gnv2.utils.cpu.has_native_bf16``), else ``f32``; ``precision="fp32"`` forces FP32. One stream, latency hint
and ``threads`` inference threads (default: the cores this process may use), as a robot runs one camera.
CPU pinning is off, so OpenVINO's worker threads never take cores away from torch or ONNX Runtime in the
same process.
"""

import os
from pathlib import Path

import numpy as np

from gnv2.runtime.backends import check_output_shape, cpu_threads, input_array
from gnv2.runtime.metadata import parse_props
from gnv2.runtime.onnxfile import check_file, first_line
from gnv2.utils import cpu
from gnv2.utils.errors import CheckpointError, UserError

RT_INFO_KEY = "gnv2"  # rt_info section holding the metadata (one JSON string per key), see export/openvino.py
INSTALL_HINT = "OpenVINO is not installed: pip install gnv2[openvino]"
PRECISIONS = {"f32": "f32", "fp32": "f32", "bf16": "bf16"}


def import_openvino():
    """``openvino`` with its telemetry opted out (unless the user set OPENVINO_TELEMETRY_OPTOUT themselves):
    the variable makes openvino_telemetry neither send anything nor write consent files under the home folder."""
    os.environ.setdefault("OPENVINO_TELEMETRY_OPTOUT", "1")
    try:
        import openvino
    except ImportError:
        raise UserError(INSTALL_HINT) from None
    return openvino


def choose_precision(requested=None, flags=None):
    """``"bf16"`` or ``"f32"``: ``requested`` (fp32/f32/bf16) when given, else what this CPU computes natively."""
    if requested is None:
        return "bf16" if cpu.has_native_bf16(flags) else "f32"
    key = str(requested).lower()
    if key not in PRECISIONS:
        raise UserError(f"--precision {requested}: choose fp32 or bf16 (default: bf16 where the CPU has AMX or "
                        f"AVX-512-BF16, else fp32)")
    return PRECISIONS[key]


def ir_path(path):
    """The ``.xml`` of an IR: the path itself, or the one ``.xml`` inside a folder (the reference's layout)."""
    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("*.xml"))
        if len(found) != 1:
            raise CheckpointError(f"{path}: a folder holding {len(found)} .xml files; give the IR's .xml itself")
        path = found[0]
    check_file(path, "OpenVINO IR")
    check_file(path.with_suffix(".bin"), "OpenVINO IR weights")
    return path


def read_ir(core, path):
    """``core.read_model`` with a one-line CheckpointError for a corrupt or truncated ``.xml``/``.bin``."""
    path = ir_path(path)
    try:
        return path, core.read_model(str(path), str(path.with_suffix(".bin")))
    except Exception as e:  # openvino raises RuntimeError for XML syntax and size mismatches alike
        raise CheckpointError(f"{path}: not a loadable OpenVINO IR (corrupt or truncated?): {first_line(e)}") from None


def read_metadata(model, path):
    """gnv2's metadata from the IR's rt_info; an IR without it (or with it mangled) is not a gnv2 export."""
    section = model.get_rt_info()[RT_INFO_KEY] if model.has_rt_info([RT_INFO_KEY]) else None
    if not isinstance(section, dict):
        raise CheckpointError(f"{path}: not a gnv2 export (no gnv2 metadata in its rt_info); "
                              f"export it with `gnv2 export --format openvino`")
    meta = parse_props({k: v.astype(str) for k, v in section.items()}, path)
    try:
        shape_ok = len(meta["imgsz"]) == 2 and all(int(s) > 0 for s in meta["imgsz"] + meta["stride"])
        names_ok = isinstance(meta["names"], list) and meta["names"]
    except (TypeError, ValueError):
        shape_ok = names_ok = False
    if not (shape_ok and names_ok):
        raise CheckpointError(f"{path}: not a gnv2 export (its metadata's names/imgsz/stride are corrupt); "
                              f"re-export it with `gnv2 export --format openvino`")
    return meta


def compile_ir(core, model, threads=None, precision="f32"):
    """The CPU compiled model: one stream, latency hint, ``threads`` threads, ``precision`` (f32/fp32/bf16)."""
    import openvino.properties as props
    import openvino.properties.hint as hints

    config = {hints.inference_precision: PRECISIONS.get(str(precision).lower(), precision), hints.performance_mode: hints.PerformanceMode.LATENCY,
              props.num_streams: 1, props.inference_num_threads: int(threads or cpu_threads()),
              "ENABLE_CPU_PINNING": False}
    return core.compile_model(model, "CPU", config)


class OpenVinoBackend:
    """An OpenVINO compiled model over a gnv2 IR, loaded once; ``run`` as ``OnnxBackend.run``."""

    def __init__(self, path, threads=None, precision=None):
        ov = import_openvino()
        core = ov.Core()
        self.path, model = read_ir(core, path)
        self.meta = read_metadata(model, self.path)
        self.precision = choose_precision(precision)
        shape = model.inputs[0].get_partial_shape()
        self.fixed_size = tuple(d.get_length() for d in shape[2:]) if shape.is_static else None
        out = model.outputs[0].get_partial_shape()
        check_output_shape([d.get_length() if d.is_static else "?" for d in out], self.meta, self.path)
        try:
            self.compiled = compile_ir(core, model, threads, self.precision)
        except RuntimeError as e:
            raise CheckpointError(f"{self.path}: OpenVINO cannot compile this IR: {first_line(e)}") from None
        self.request = self.compiled.create_infer_request()

    def run(self, x):
        x = input_array(x, self.fixed_size, self.path)
        batch = self.compiled.inputs[0].get_partial_shape()[0]
        if batch.is_static and batch.get_length() != len(x):
            out = self.run_frame_by_frame(x)
        else:
            out = self.infer(x)
        check_output_shape(out.shape, self.meta, self.path)
        return out

    def infer(self, x):
        return np.array(self.request.infer({0: x})[0], dtype=np.float32, copy=True)

    def run_frame_by_frame(self, x):
        """A batch-1 graph fed a batch: one frame at a time (rows of NMS detections renumbered by frame)."""
        outs = []
        for i in range(len(x)):
            out = self.infer(x[i:i + 1])
            if self.meta.get("nms"):
                out[:, 0] = i
            outs.append(out)
        return np.concatenate(outs)
