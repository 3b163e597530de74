"""Latency of models x formats x image sizes, measured side by side in one process.

Runners are timed round-robin (one frame each, in turn, ``runs`` times) so that load drifting on a
shared machine hits every runner alike; warm-up calls are excluded. ONNX Runtime's idle threads sleep
rather than spin (``spin=False``), else the sessions waiting for their turn slow the one running. Each
round visits the runners in its own order (a shuffle seeded by ``ORDER_SEED``: the same orders every run),
because a runner pays for whatever the one before it leaves spinning: of two equal OpenVINO IRs of YOLOv8s
(gnv2's and the reference's) timed after the torch model in a fixed order, the one right after torch took
1.14x the other's time, 0.86x with the two swapped (AMD EPYC, Zen 5, 2 threads, libgomp's default spin).
The rows a ratio compares (one size and format: every model, gnv2's file and the reference's) are visited
back to back (``comparison_group``), and the summary quotes each ratio of medians with the median of its
per-round ratios: a round of a 320 + 640 bench lasts seconds, over which a shared host's load drifts.
The CLI also shortens OpenMP's spin before torch loads for ``bench`` and ``profile``
(``gnv2.train.shorten_openmp_spin``), as it does for training.
Latency is the model call on a letterboxed real frame (preprocessing and NMS excluded, they are the
same for every format). Achieved GFLOPS = the model's GFLOPs (gnv2.models.profile) at that size / median seconds.
Formats come from the table (``gnv2.runtime.formats``); one whose runtime offers BF16 is timed at each
precision this CPU computes natively (``gnv2.utils.cpu``), e.g. ``openvino:fp32`` and ``openvino:bf16``.
"""

import json
import random
import re
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from gnv2.export.images import sample_frames
from gnv2.runtime.backends import cpu_threads, deploy_copy, make_session, torch_frame
from gnv2.runtime.detector import preprocess
from gnv2.runtime.formats import BENCH_FORMATS, FORMATS, get_format, open_file
from gnv2.runtime.loader import load_model
from gnv2.utils.cpu import cpu_model, has_native_bf16  # cpu_model: read from here by the grid and benchmarks
from gnv2.utils.errors import UnsupportedError, UserError

ORDER_SEED = 0  # the rounds' visiting orders (time_round_robin)
LATENCY_CALIB = 8  # INT8 calibration frames when only timing: the quantised graph's ops do not depend on them


def latency_formats(int8=False):
    """The formats the grid's latency columns and ``gnv2 profile --all`` time: FP32 ONNX, and its INT8 with
    ``int8`` (names of the table of formats: a renamed entry fails here, not as a missing column)."""
    return [get_format(f).name for f in ("onnx", *(("onnx-int8",) if int8 else ()))]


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
            self.model(torch_frame(x))  # the layout TorchBackend runs (channels-last)


class OnnxRunner:
    def __init__(self, path, threads):
        self.path = path
        self.session = make_session(path, threads=threads, providers=["CPUExecutionProvider"], spin=False)
        self.name = self.session.get_inputs()[0].name

    def __call__(self, x):
        self.session.run(None, {self.name: x})


class BackendRunner:
    """A format's own runner (the table's), opened on the CPU with sleeping idle threads, at ``precision``."""

    def __init__(self, path, threads, precision=None):
        self.path = Path(path)
        self.backend = open_file(path, threads=threads, providers=["CPUExecutionProvider"], spin=False,
                                 precision=precision)

    def __call__(self, x):
        self.backend.run(x)


def make_runner(model, fmt, imgsz, threads, workdir, calib, data, precision=None):
    """A callable running one frame of ``model`` in ``fmt`` (exports into ``workdir`` first)."""
    if fmt == "torch":
        return TorchRunner(model)
    from gnv2.export.exporter import export

    path = Path(workdir) / f"{model.model_name.replace('/', '_')}_{int(imgsz)}{get_format(fmt).suffix}"
    if not path.is_file():  # one export serves every precision it is timed at
        export(model, fmt, imgsz=imgsz, out=path, calib=calib, data=data, parity=False, progress=False,
               log=lambda *a: None)
    if fmt in ("onnx", "onnx-fp16", "onnx-int8"):
        return OnnxRunner(path, threads)  # the bare session: what the grid's latency columns time
    return BackendRunner(path, threads, precision)


def bench_variants(formats, precision=None, flags=None, log=print):
    """[(format, precision, label)] to time: ``formats`` (names, or "all": every bench format whose runtime
    is installed), each at ``precision`` where its runtime offers it, else at every precision it offers
    that this CPU computes natively (BF16 only with AMX or AVX-512-BF16), labelled ``name:precision``."""
    every = formats == "all" or list(formats) == ["all"]
    names = list(BENCH_FORMATS) if every else list(formats)
    unknown = [f for f in names if f not in BENCH_FORMATS]
    if unknown:
        raise UserError(f"--formats: unknown {unknown}; choose from {', '.join(BENCH_FORMATS)} or all")
    variants = []
    for name in names:
        fmt = FORMATS[name]
        try:
            fmt.require()
        except UnsupportedError as e:
            if not every:
                raise
            log(f"bench: {name} skipped ({e})")
            continue
        native = [p for p in fmt.precisions if p == "fp32" or has_native_bf16(flags)]
        chosen = [precision] if precision in fmt.precisions else native
        variants += [(name, p, name if len(fmt.precisions) == 1 else f"{name}:{p}") for p in chosen]
    return variants


def round_orders(keys, runs, seed=ORDER_SEED, group=None):
    """The order each of ``runs`` rounds visits ``keys`` in: a seeded shuffle per round, so no runner always
    follows the same one (and pays for what that one leaves spinning), and every run repeats the orders.
    Keys with one ``group(key)`` are visited one after another (in a shuffled order of their own), so the
    runners a ratio compares meet the same load: a whole round of a 320 and 640 bench is seconds long."""
    rng, groups = random.Random(seed), {}
    for key in keys:
        groups.setdefault(group(key) if group else key, []).append(key)
    members = list(groups.values())
    return [[k for g in rng.sample(members, len(members)) for k in rng.sample(g, len(g))] for _ in range(runs)]


def time_round_robin(runners, inputs, runs, warmup, seed=ORDER_SEED, group=None):
    """{key: list of seconds} (in ``runners``' order) with every runner called once per round, each round in
    its own seeded order (``round_orders``)."""
    for key, run in runners.items():
        for _ in range(warmup):
            run(inputs[key])
    times = {key: [] for key in runners}
    for order in round_orders(runners, runs, seed, group):
        for key in order:
            t = time.perf_counter()
            runners[key](inputs[key])
            times[key].append(time.perf_counter() - t)
    return times


def comparison_group(key):
    """Rows a ratio compares, timed back to back: one image size and format, gnv2's file and the
    reference's (``ref-`` rows), every model."""
    return key[2], key[1].removeprefix("ref-")


def bench(models, imgsz, formats=("torch", "onnx", "onnx-int8"), threads=None, runs=50, warmup=5, calib=32,
          data=None, profile=False, precision=None, reference=None, log=print):
    """One row per (image size, model, format[:precision]): median/p90 latency in ms, GFLOPs, achieved GFLOPS.

    ``imgsz``: one size or several, all timed in the same rounds. ``reference``: the shared bench script
    (``../shared/bench/reference.sh``), whose own ONNX and OpenVINO exports of each model it knows join the
    rounds as ``ref-onnx`` / ``ref-openvino[:precision]`` rows (``gnv2.export.reference_files``).
    """
    from gnv2.models.profile import count_gflops

    sizes = [int(imgsz)] if isinstance(imgsz, (int, np.integer)) else [int(s) for s in imgsz]
    variants = bench_variants(formats, precision, log=log)
    threads = int(threads or cpu_threads())
    torch.set_num_threads(threads)
    runners, inputs, info = {}, {}, {}
    with tempfile.TemporaryDirectory(prefix="gnv2_bench_") as tmp:
        loaded = {str(spec): load_model(spec).model for spec in models}  # a zoo name: random weights
        refs = reference_rows(reference, loaded, sizes, variants, threads, tmp, data, log) if reference else {}
        stages = {spec: layer_stages(model) for spec, model in loaded.items()}
        for size in sizes:
            x = timing_input(size)
            for spec, model in loaded.items():
                gflops = count_gflops(model, size)
                for name, prec, label in variants:
                    key = (spec, label, size)
                    runners[key] = make_runner(model, name, size, threads, tmp, calib, data, prec)
                    inputs[key] = x if name == "torch" else x.numpy()
                    info[key] = (gflops, prec if ":" in label else None, "gnv2")  # None: the format's own
                for key in [k for k in refs if k[0] == spec and k[2] == size]:
                    runners[key], inputs[key] = refs[key], x.numpy()
                    info[key] = (gflops, key[1].partition(":")[2] or None, "reference")
        times = time_round_robin(runners, inputs, int(runs), int(warmup), group=comparison_group)
        rows = [summarise(key, t, *info[key], threads) for key, t in times.items()]
        if profile:
            for row, (key, runner) in zip(rows, runners.items()):
                if str(getattr(runner, "path", "")).endswith(".onnx"):
                    row["op_profile"], row["stage_profile"] = op_profile(runner.path, inputs[key], threads,
                                                                         stages.get(key[0]))
    return rows


def reference_rows(script, loaded, sizes, variants, threads, workdir, data, log):
    """The reference's runners for every model it knows (a gnv2-only model is skipped with a line)."""
    from gnv2.export.reference_files import reference_runners

    names = {name for name, _, _ in variants}
    precisions = sorted({p for name, p, _ in variants if name.startswith("openvino")}) or ["fp32"]
    runners = {}
    for spec, model in loaded.items():
        try:
            runners.update(reference_runners(script, spec, model.nc, sizes, names, threads, precisions,
                                             Path(workdir) / f"ref-{len(runners)}", data, log))
        except UserError as e:
            log(f"bench: no reference rows for {spec} ({e})")
    return runners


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


def summarise(key, seconds, gflops, precision, source, threads):
    stats = latency_stats(seconds)
    return {"model": key[0], "format": key[1], "imgsz": int(key[2]), "precision": precision, "source": source,
            "threads": threads, **stats, "gflops": round(float(gflops), 3),
            "achieved_gflops": round(gflops / (stats["median_ms"] / 1e3), 2),
            "round_ms": [round(t * 1e3, 3) for t in seconds]}  # per round, for the paired ratios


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
    """Markdown: one row per (image size, model, format), with latency ratios to the first model in the same
    format and to the same model's FP32 ONNX at that size."""
    first = rows[0]["model"] if rows else None
    ref = {(r["imgsz"], r["format"]): r["median_ms"] for r in rows if r["model"] == first}
    fp32 = {(r["imgsz"], r["model"]): r["median_ms"] for r in rows if r["format"] == "onnx"}
    lines = [f"| model | format | imgsz | precision | threads | median ms | p90 ms | GFLOPs | achieved GFLOPS | "
             f"× {first} | × onnx fp32 |", "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        vs_first = r["median_ms"] / ref.get((r["imgsz"], r["format"]), float("nan"))
        vs_fp32 = r["median_ms"] / fp32.get((r["imgsz"], r["model"]), float("nan"))
        lines.append(f"| {r['model']} | {r['format']} | {r['imgsz']} | {r.get('precision') or '—'} | {r['threads']} | "
                     f"{r['median_ms']:.1f} | {r['p90_ms']:.1f} | {r['gflops']:.2f} | {r['achieved_gflops']:.1f} | "
                     f"{vs_first:.2f} | {vs_fp32:.2f} |")
    return "\n".join(lines)


def fastest(rows):
    """{(imgsz, model): the fastest of gnv2's own rows} (the reference's rows are compared, not chosen)."""
    best = {}
    for r in rows:
        key = (r["imgsz"], r["model"])
        if r.get("source", "gnv2") == "gnv2" and (key not in best or r["median_ms"] < best[key]["median_ms"]):
            best[key] = r
    return best


def paired_ratio(a, b):
    """Median and quartiles of ``a``'s time over ``b``'s, round by round (each round's two calls met the same
    load), e.g. ' (per round: 1.01, IQR 0.98-1.04)'; '' where the rows carry no rounds of equal count."""
    ra, rb = a.get("round_ms"), b.get("round_ms")
    if not ra or not rb or len(ra) != len(rb):
        return ""
    q1, q2, q3 = np.percentile(np.asarray(ra) / np.asarray(rb), [25, 50, 75])
    return f" (per round: {q2:.2f}, IQR {q1:.2f}-{q3:.2f})"


def format_summary(rows):
    """The lines under the table: the fastest format per model and size, each model's best over the first
    model's best, and each gnv2 format over the reference's own file of the same format and precision; each
    ratio of medians with the median of its per-round ratios beside it."""
    best, lines = fastest(rows), []
    first = rows[0]["model"] if rows else None
    for (size, model), r in best.items():
        line = f"fastest {model} @ {size}: {r['format']} {r['median_ms']:.1f} ms"
        base = best.get((size, first))
        if model != first and base:
            line += (f"; best-format ratio {model} / {first} = {r['median_ms'] / base['median_ms']:.2f}"
                     f"{paired_ratio(r, base)} ({r['format']} vs {base['format']})")
        lines.append(line)
    ours = {(r["imgsz"], r["model"], r["format"]): r for r in rows if r.get("source", "gnv2") == "gnv2"}
    for r in rows:
        if r.get("source") == "reference":
            mine = ours.get((r["imgsz"], r["model"], r["format"][len("ref-"):]))
            if mine:
                lines.append(f"{r['model']} @ {r['imgsz']}: gnv2 {mine['format']} {mine['median_ms']:.1f} ms / reference "
                             f"{r['format']} {r['median_ms']:.1f} ms = {mine['median_ms'] / r['median_ms']:.2f}"
                             f"{paired_ratio(mine, r)}")
    return "\n".join(lines)


def format_profile(rows, top=8):
    out = []
    for r in rows:
        if "op_profile" in r:
            ops = ", ".join(f"{p['op']} {100 * p['share']:.1f}%" for p in r["op_profile"][:top])
            stages = ", ".join(f"{p['stage']} {p['ms']:.1f} ms" for p in r["stage_profile"])
            out.append(f"{r['model']} {r['format']}: {ops}\n    by stage: {stages}")
    return "\n".join(out)
