"""The one table of deploy formats: what each is, which module writes it and which runs it.

The exporter, ``gnv2 bench``, the grid's latency columns, ``open_backend`` (so ``Detector``) and the
CLI's ``--format`` choices all read this table. Writers and runners are dotted names resolved only when
used, so this module imports nothing heavy and the room rule holds (runtime never imports export).
A new format is one entry here plus its writer (in ``gnv2/export``) and runner (in ``gnv2/runtime``).

Writer contract: ``writer(fp32_onnx, out, **kw)`` where ``kw`` holds the keywords its signature names
among ``WRITER_KEYWORDS`` (deploy, meta, imgsz, batch, dynamic, int8, frames, keep_head_fp32,
weight_bits, progress, log). Runner contract: ``runner(path, **kw)`` among ``RUNNER_KEYWORDS`` (threads,
providers, precision, imgsz, spin), returning an object with ``.meta`` and ``.run(x)``.
"""

import importlib
import importlib.util
import inspect
from dataclasses import dataclass
from pathlib import Path

from gnv2.utils.errors import UnsupportedError, UserError

FP32_TOL = 1e-4  # FP32 exports must reproduce PyTorch's outputs this closely (gnv2.export.parity)
OPENVINO_FP32_TOL = 1e-3  # OpenVINO's CPU plugin reorders FP32 sums (its own kernels); still far below a pixel
WRITER_KEYWORDS = ("deploy", "meta", "imgsz", "batch", "dynamic", "int8", "frames", "keep_head_fp32", "weight_bits",
                   "progress", "log")
RUNNER_KEYWORDS = ("threads", "providers", "precision", "imgsz", "spin")


@dataclass(frozen=True)
class Format:
    name: str
    suffix: str  # what the exporter appends to the weights' stem ("-int8.onnx")
    runner: str  # "module:callable" opening a file of this format
    writer: str = None  # "module:callable" writing it from the FP32 ONNX (None: the FP32 ONNX itself)
    parity_tol: float = None  # max abs difference to PyTorch that passes (None: reported, judged by mAP)
    bench: bool = True  # ``gnv2 bench`` can time it on this kind of machine (CPU)
    int8: bool = False  # an INT8 format: its writer calibrates on frames of --data
    needs: str = None  # the Python module it needs, with the install line when missing
    install: str = None
    traced: bool = False  # the FP32 ONNX is traced straight to the output (its writer only adds a sidecar)
    precisions: tuple = ("fp32",)  # what its runtime can compute in on CPU (chosen at load: gnv2.utils.cpu)
    companions: tuple = ()  # suffixes of the files written beside it (an IR's .bin): removed with it
    switches: tuple = ()  # (switch, entry): what the reference's int8=True / half=True ask for with this format

    @property
    def extension(self) -> str:
        """The file's own suffix (".onnx", ".xml"): how ``open_backend`` knows a file's runner."""
        return "." + self.suffix.rsplit(".", 1)[-1]

    def require(self):
        """Fail in one line, before any work, where this format's runtime is not installed."""
        if self.needs and importlib.util.find_spec(self.needs) is None:
            raise UnsupportedError(f"--format {self.name} needs the `{self.needs}` package, not installed here: "
                                   f"{self.install}")


ONNX_RUNNER = "gnv2.runtime.backends:OnnxBackend"
OPENVINO_RUNNER = "gnv2.runtime.openvino_backend:OpenVinoBackend"
OPENVINO_INSTALL = "pip install 'gnv2[openvino]'"
BF16 = ("fp32", "bf16")  # OpenVINO's INFERENCE_PRECISION_HINT
FORMATS = {f.name: f for f in (
    Format("torch", ".pt", "gnv2.runtime.loader:open_torch"),
    Format("onnx", ".onnx", ONNX_RUNNER, parity_tol=FP32_TOL, traced=True,
           switches=(("int8", "onnx-int8"), ("half", "onnx-fp16"))),
    Format("onnx-opencv", "-opencv.onnx", ONNX_RUNNER, "gnv2.export.opencv:write_opencv",
           parity_tol=FP32_TOL, bench=False, traced=True),
    Format("onnx-fp16", "-fp16.onnx", ONNX_RUNNER, "gnv2.export.fp16:convert_fp16",
           switches=(("half", "onnx-fp16"),)),
    Format("onnx-int8", "-int8.onnx", ONNX_RUNNER, "gnv2.export.int8:quantize_int8", int8=True,
           switches=(("int8", "onnx-int8"),)),
    Format("engine", ".engine", "gnv2.runtime.engine:EngineBackend", "gnv2.export.tensorrt:build_engine",
           bench=False, needs="tensorrt", install="pip install tensorrt (and a CUDA GPU)",
           switches=(("int8", "engine"), ("half", "engine"))),  # FP16 always; int8 calibrates it (exporter)
    Format("openvino", ".xml", OPENVINO_RUNNER, "gnv2.export.openvino:write_openvino",
           parity_tol=OPENVINO_FP32_TOL, needs="openvino", install=OPENVINO_INSTALL, precisions=BF16,
           companions=(".bin",), switches=(("int8", "openvino-int8"),)),
    Format("openvino-int8", "-int8.xml", OPENVINO_RUNNER, "gnv2.export.openvino:write_openvino", int8=True,
           needs="openvino", install=OPENVINO_INSTALL, precisions=BF16, companions=(".bin",),
           switches=(("int8", "openvino-int8"),)),
)}


def export_formats():
    """The names ``gnv2 export --format`` takes: every entry but torch (read when asked, so an entry added
    at run time, as a test does, is exportable at once)."""
    return tuple(name for name in FORMATS if name != "torch")


EXPORT_FORMATS = export_formats()
BENCH_FORMATS = tuple(name for name, f in FORMATS.items() if f.bench)


def get_format(name, choices=None, flag="--format") -> Format:
    """The table's entry for ``name``; a name outside ``choices`` (default: all) is one error line."""
    choices = tuple(FORMATS) if choices is None else tuple(choices)
    if name not in choices:
        raise UserError(f"{flag} {name!r}: choose one of {', '.join(choices)}")
    return FORMATS[name]


def switched_format(name, int8=False, half=False) -> Format:
    """The entry ``--format name`` with the reference's ``int8=True`` / ``half=True`` asks for: onnx + int8 is
    onnx-int8, onnx + half onnx-fp16, openvino + int8 openvino-int8; an engine is built FP16 either way and
    int8 calibrates it. A switch the format has no entry for is one error line saying why."""
    fmt = get_format(name, export_formats())
    asked = [s for s, on in (("int8", int8), ("half", half)) if on]
    for switch in asked:
        target = dict(fmt.switches).get(switch)
        if target is None:
            flags = " ".join(f"--{s}" for s in asked)
            raise UserError(f"--format {name} {flags}: {_no_switch(fmt, switch)}")
        fmt = FORMATS[target]
    return fmt


def _no_switch(fmt, switch) -> str:
    if switch == "half" and "bf16" in fmt.precisions:  # OpenVINO: FP32 weights, the precision is the CPU's
        return (f"{fmt.name} keeps FP32 weights and computes in {' or '.join(fmt.precisions)} by what the CPU "
                "offers, chosen when the file is loaded (--precision to force); export it without --half")
    having = [f.name for f in FORMATS.values() if switch in dict(f.switches)]
    return f"{fmt.name} has no {'INT8' if switch == 'int8' else 'FP16'} variant (formats that do: {', '.join(having)})"


def format_of_file(path) -> Format:
    """The first entry whose file suffix ``path`` has (every .onnx shares one runner), or None."""
    suffix = Path(str(path)).suffix.lower()
    return next((f for f in FORMATS.values() if f.extension == suffix), None)


def resolve(dotted):
    """``"package.module:attr"`` -> the attribute, imported now."""
    module, _, attr = dotted.partition(":")
    return getattr(importlib.import_module(module), attr)


def call_with(fn, *args, **available):
    """``fn(*args, **kw)`` with the keywords of ``available`` that ``fn``'s signature names (the writer and
    runner contracts above): each module takes what it needs and no adapter layer sits between."""
    params = inspect.signature(fn).parameters
    return fn(*args, **{k: v for k, v in available.items() if k in params})


def open_file(path, precision=None, **options):
    """The runner of ``path`` by its suffix, or None for an unknown suffix. Options are RUNNER_KEYWORDS;
    ``precision`` None picks one from the CPU's flags among those the runtime offers (``runner.precision``)."""
    from gnv2.utils.cpu import choose_precision

    fmt = format_of_file(path)
    if fmt is None:
        return None
    fmt.require()
    chosen = choose_precision(precision, fmt.precisions)
    options = {k: v for k, v in options.items() if k in RUNNER_KEYWORDS}
    runner = call_with(resolve(fmt.runner), path, precision=chosen, **options)
    if getattr(runner, "precision", None) is None:
        runner.precision = chosen
    return runner


def precision_line(path, precision):
    """``precision bf16 (this CPU has amx_bf16)`` for a file whose runtime offers a choice (what ``predict``
    prints once), else None: an ONNX or TorchScript run has no precision to choose."""
    from gnv2.utils.cpu import precision_reason

    fmt = format_of_file(path)
    if fmt is None or len(fmt.precisions) < 2:
        return None
    return f"{fmt.name} precision {precision_reason('bf16' if precision == 'bf16' else 'fp32')}"
