"""Latency of models x formats, measured side by side in one process.

Runners are timed round-robin (one frame each, in turn, ``runs`` times) so that load drifting on a
shared machine hits every runner alike; warm-up calls are excluded. ONNX Runtime's idle threads sleep
rather than spin (``spin=False``), else the sessions waiting for their turn slow the one running.
Latency is the model call on a letterboxed real frame (preprocessing and NMS excluded, they are the
same for every format). Achieved GFLOPS = the model's GFLOPs (gnv2.models.profile) at that size / median seconds.
"""

import json
import platform
import re
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from gnv2.export.images import sample_frames
from gnv2.runtime.backends import cpu_threads, deploy_copy, make_session
from gnv2.runtime.detector import preprocess
from gnv2.runtime.loader import load_model
from gnv2.utils.errors import UserError

BENCH_FORMATS = ("torch", "onnx", "onnx-fp16", "onnx-int8")
LATENCY_CALIB = 8  # INT8 calibration frames when only timing: the quantised graph's ops do not depend on them


def cpu_model():
    """The CPU's name ('model name' in /proc/cpuinfo, else platform.processor()): latency is only comparable on one."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def latency_setup(threads=None, runs=20, warmup=3):
    """How ``onnx_latency`` times, and where: what a latency table must say beside its numbers."""
    import onnxruntime

    return {"cpu": cpu_model(), "threads": int(threads or cpu_threads()), "rounds": int(runs), "warmup": int(warmup),
            "onnxruntime": onnxruntime.__version__, "batch": 1, "spinning": False}


def timing_input(imgsz):
    """A letterboxed real frame (1, 3, S, S): what every timed runner is fed."""
    frame, _ = sample_frames(1)
    return preprocess(frame, imgsz)[0]


class TorchRunner:
    def __init__(self, model):
        self.model = deploy_copy(model)

    def __call__(self, x):
        with torch.no_grad():
            self.model(x)


class OnnxRunner:
    def __init__(self, path, threads):
        self.path = path
        self.session = make_session(path, threads=threads, providers=["CPUExecutionProvider"], spin=False)
        self.name = self.session.get_inputs()[0].name

    def __call__(self, x):
        self.session.run(None, {self.name: x})


def make_runner(model, fmt, imgsz, threads, workdir, calib, data):
    """A callable running one frame of ``model`` in ``fmt`` (exports into ``workdir`` first)."""
    if fmt == "torch":
        return TorchRunner(model)
    from gnv2.export.exporter import export

    path = Path(workdir) / f"{model.model_name.replace('/', '_')}_{fmt}.onnx"
    export(model, fmt, imgsz=imgsz, out=path, calib=calib, data=data, parity=False, progress=False)
    return OnnxRunner(path, threads)


def time_round_robin(runners, inputs, runs, warmup):
    """{key: list of seconds} with every runner called once per round."""
    for key, run in runners.items():
        for _ in range(warmup):
            run(inputs[key])
    times = {key: [] for key in runners}
    for _ in range(runs):
        for key, run in runners.items():
            t = time.perf_counter()
            run(inputs[key])
            times[key].append(time.perf_counter() - t)
    return times


def bench(models, imgsz=640, formats=("torch", "onnx", "onnx-int8"), threads=None, runs=50, warmup=5, calib=32,
          data=None, profile=False):
    """One row per (model, format): median/p90 latency in ms, GFLOPs, achieved GFLOPS, threads."""
    from gnv2.models.profile import count_gflops

    unknown = [f for f in formats if f not in BENCH_FORMATS]
    if unknown:
        raise UserError(f"--formats: unknown {unknown}; choose from {', '.join(BENCH_FORMATS)}")
    threads = int(threads or cpu_threads())
    torch.set_num_threads(threads)
    x = timing_input(imgsz)
    runners, inputs, info = {}, {}, {}
    with tempfile.TemporaryDirectory(prefix="gnv2_bench_") as tmp:
        stages = {}
        for spec in models:
            model = load_model(spec).model  # a zoo name: random weights; a .pt: its own
            gflops = count_gflops(model, imgsz)
            stages[str(spec)] = layer_stages(model)
            for fmt in formats:
                key = (str(spec), fmt)
                runners[key] = make_runner(model, fmt, imgsz, threads, tmp, calib, data)
                inputs[key] = x if fmt == "torch" else x.numpy()
                info[key] = gflops
        times = time_round_robin(runners, inputs, int(runs), int(warmup))
        rows = [summarise(key, t, info[key], imgsz, threads) for key, t in times.items()]
        if profile:
            for row, (key, runner) in zip(rows, runners.items()):
                if isinstance(runner, OnnxRunner):
                    row["op_profile"], row["stage_profile"] = op_profile(runner.path, inputs[key], threads,
                                                                         stages[key[0]])
    return rows


def onnx_latency(models, formats=("onnx",), threads=None, runs=20, warmup=3, calib=LATENCY_CALIB, data=None):
    """{key: {fmt: {runs, median_ms, p90_ms}} or {"error": text}} for ``models`` = {key: (model, imgsz)}.

    ONNX Runtime on CPU, batch 1, ``threads`` intra-op threads (default: all cores): every model is
    exported to every format first, then all are timed round-robin in this process, as ``bench`` does, so
    the rows of a table share the machine's noise. A model that fails to export gets its error instead.
    """
    threads = int(threads or cpu_threads())
    runners, inputs, out = {}, {}, {}
    with tempfile.TemporaryDirectory(prefix="gnv2_latency_") as tmp:
        for i, (key, (model, imgsz)) in enumerate(models.items()):
            workdir = Path(tmp) / str(i)
            workdir.mkdir()
            try:
                x = timing_input(imgsz).numpy()
                mine = {(key, fmt): make_runner(model, fmt, imgsz, threads, workdir, calib, data) for fmt in formats}
            except Exception as e:  # noqa: BLE001 - one row's failure leaves the other rows' latency
                out[key] = {"error": " ".join(f"{type(e).__name__}: {e}".split())}
                continue
            runners.update(mine)
            inputs.update({k: x for k in mine})
        times = time_round_robin(runners, inputs, int(runs), int(warmup))
    for (key, fmt), seconds in times.items():
        out.setdefault(key, {})[fmt] = latency_stats(seconds)
    return {key: out[key] for key in models}


def latency_stats(seconds):
    """Runs, median and p90 in ms of one runner's timed calls."""
    ms = np.asarray(seconds) * 1e3
    return {"runs": len(ms), "median_ms": round(float(np.median(ms)), 3),
            "p90_ms": round(float(np.percentile(ms, 90)), 3)}


def layer_stages(model):
    """{layer index: 'backbone' | 'neck' | 'head'} from the model's YAML sections (head = the Detect row)."""
    n_backbone, n_layers = len(model.yaml["backbone"]), len(model.layers)
    return {i: "backbone" if i < n_backbone else "head" if i == n_layers - 1 else "neck" for i in range(n_layers)}


def summarise(key, seconds, gflops, imgsz, threads):
    stats = latency_stats(seconds)
    return {"model": key[0], "format": key[1], "imgsz": int(imgsz), "threads": threads, **stats,
            "gflops": round(float(gflops), 3), "achieved_gflops": round(gflops / (stats["median_ms"] / 1e3), 2)}


LAYER_NAME = re.compile(r"^/layers\.(\d+)/")


def op_profile(path, x, threads, stages=None, runs=10):
    """onnxruntime's profiler: kernel time per op type, top first, and per model stage.

    A node is put in its stage by its exported name (``/layers.N/...``); the layout reorders that
    onnxruntime inserts itself carry no layer name and are counted as their own stage, ``layout``.
    """
    with tempfile.TemporaryDirectory(prefix="gnv2_prof_") as tmp:
        session = make_session(path, threads=threads, providers=["CPUExecutionProvider"],
                               profile_prefix=Path(tmp) / "ort")
        name = session.get_inputs()[0].name
        for _ in range(runs):
            session.run(None, {name: x})
        events = json.loads(Path(session.end_profiling()).read_text())
    per_op, per_stage = {}, {}
    for e in events:
        if e.get("cat") == "Node" and e.get("name", "").endswith("_kernel_time"):
            op = e["args"]["op_name"]
            per_op[op] = per_op.get(op, 0) + e["dur"]
            layer = LAYER_NAME.match(e["name"])
            stage = (stages or {}).get(int(layer.group(1)), "other") if layer else "layout"
            per_stage[stage] = per_stage.get(stage, 0) + e["dur"]
    return _shares(per_op, "op", runs), _shares(per_stage, "stage", runs)


def _shares(micros, label, runs):
    total = sum(micros.values()) or 1
    top = sorted(micros.items(), key=lambda kv: -kv[1])
    return [{label: k, "ms": round(us / runs / 1e3, 3), "share": round(us / total, 4)} for k, us in top]


def format_table(rows):
    """Markdown: one row per (model, format), with latency ratios to the first model and to FP32 ONNX."""
    first = rows[0]["model"] if rows else None
    ref = {r["format"]: r["median_ms"] for r in rows if r["model"] == first}
    fp32 = {r["model"]: r["median_ms"] for r in rows if r["format"] == "onnx"}
    lines = [f"| model | format | imgsz | threads | median ms | p90 ms | GFLOPs | achieved GFLOPS | "
             f"× {first} | × onnx fp32 |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        vs_first = r["median_ms"] / ref[r["format"]] if r["format"] in ref else float("nan")
        vs_fp32 = r["median_ms"] / fp32[r["model"]] if r["model"] in fp32 else float("nan")
        lines.append(f"| {r['model']} | {r['format']} | {r['imgsz']} | {r['threads']} | {r['median_ms']:.1f} | "
                     f"{r['p90_ms']:.1f} | {r['gflops']:.2f} | {r['achieved_gflops']:.1f} | {vs_first:.2f} | "
                     f"{vs_fp32:.2f} |")
    return "\n".join(lines)


def format_profile(rows, top=8):
    out = []
    for r in rows:
        if "op_profile" in r:
            ops = ", ".join(f"{p['op']} {100 * p['share']:.1f}%" for p in r["op_profile"][:top])
            stages = ", ".join(f"{p['stage']} {p['ms']:.1f} ms" for p in r["stage_profile"])
            out.append(f"{r['model']} {r['format']}: {ops}\n    by stage: {stages}")
    return "\n".join(out)
