"""The reference implementation's own exports, timed beside gnv2's (``gnv2 bench --reference SCRIPT``).

``SCRIPT`` is ``../shared/bench/reference.sh``: it exports the reference's ONNX (``SCRIPT onnx``) and
OpenVINO IR (``SCRIPT openvino [--int8 --data D]``) of a model in a venv of its own and prints one JSON
line per file. gnv2 never imports the reference: it runs the script in a child process and times the
files it wrote with the same runtimes, in the same interleaved rounds as its own formats. The
reference's files carry no gnv2 metadata, so they are run raw (``RawOnnx``, ``RawOpenVino``).
"""

import json
import subprocess
from pathlib import Path

from gnv2.runtime.backends import make_session
from gnv2.utils.errors import UserError

REFERENCE_TIMEOUT_S = 1800  # a first run builds the reference's venv (minutes)


class RawOnnx:
    """An onnxruntime session over any ONNX file (no gnv2 metadata needed): only to time it."""

    def __init__(self, path, threads):
        self.path = Path(path)
        self.session = make_session(path, threads=threads, providers=["CPUExecutionProvider"], spin=False)
        self.name = self.session.get_inputs()[0].name

    def __call__(self, x):
        self.session.run(None, {self.name: x})


class RawOpenVino:
    """Any OpenVINO IR compiled as gnv2's OpenVINO runner compiles its own (threads, latency hint, precision)."""

    def __init__(self, path, threads, precision):
        from gnv2.runtime.openvino_backend import compile_ir, import_openvino, read_ir

        core = import_openvino().Core()
        self.path, model = read_ir(core, path)
        self.request = compile_ir(core, model, threads, "f32" if precision == "fp32" else precision)\
            .create_infer_request()

    def __call__(self, x):
        self.request.infer({0: x})


def run_reference(script, command, model, nc, sizes, out, extra=()):
    """The JSON lines ``script command`` prints for ``model`` at ``sizes`` into ``out``; a failure is one line."""
    argv = ["bash", str(script), command, "--out", str(out), "--model", str(model), "--nc", str(int(nc)),
            "--imgsz", *[str(int(s)) for s in sizes], *extra]
    try:
        done = subprocess.run(argv, capture_output=True, text=True, timeout=REFERENCE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise UserError(f"--reference {script} {command}: no answer in {REFERENCE_TIMEOUT_S} s") from None
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise UserError(f"--reference {script} {command} --model {model}: exit code {done.returncode}: {tail}")
    return [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]


def reference_runners(script, model, nc, sizes, formats, threads, precisions, workdir, data=None, log=print):
    """{(model, "ref-<format>[:precision]", imgsz): runner} for the reference's files of ``model``.

    ``formats`` are gnv2 bench formats: "onnx" brings the reference's ONNX, "openvino" its FP32 IR (at
    each of ``precisions``), "openvino-int8" its NNCF INT8 IR (needs ``data``).
    """
    if not Path(script).is_file():
        raise UserError(f"--reference {script}: no such file (the shared bench script: ../shared/bench/reference.sh)")
    runners = {}
    if "onnx" in formats:
        for line in run_reference(script, "onnx", model, nc, sizes, workdir):
            runners[(str(model), "ref-onnx", int(line["imgsz"]))] = RawOnnx(line["file"], threads)
    wanted = [("openvino", ())] if "openvino" in formats else []
    if "openvino-int8" in formats:
        if data is None:
            log("--reference: the reference's INT8 IR needs --data (calibration images); skipped")
        else:
            wanted.append(("openvino-int8", ("--int8", "--data", str(data))))
    for name, extra in wanted:
        for line in run_reference(script, "openvino", model, nc, sizes, workdir, extra):
            for precision in precisions:
                label = f"ref-{name}" + (f":{precision}" if len(precisions) > 1 else "")
                runners[(str(model), label, int(line["imgsz"]))] = RawOpenVino(line["xml"], threads, precision)
    return runners
