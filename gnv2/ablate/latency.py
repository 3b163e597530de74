"""The grid's latency columns: every done or profiled row exported to ONNX and timed in one process.

GFLOPs mislead across model families (GNV2's are 0.65x YOLOv8s's, its CPU latency is not), so the
report measures what a robot pays: ONNX Runtime on CPU, FP32 (and INT8 with ``int8``), batch 1, at the
row's image size, all cores, median and p90 of rounds in which every row runs once in turn
(``gnv2.export.bench.onnx_latency``), so load drifting on a shared machine hits every row alike. A
trained row is timed from its own best.pt, a profile-only row from the zoo model (random weights:
latency does not depend on them). The numbers go to ``DIR/latency.json`` with the CPU they were taken
on; a later report over the same rows, weights and machine reads them back instead of timing again,
and any change re-times every row, never a mix of processes.
"""

import json
import time
from pathlib import Path

from gnv2.ablate.report import collect
from gnv2.ablate.runner import _one_line
from gnv2.ablate.state import LATENCY_FILE, read_latency, read_row, row_weights
from gnv2.export.bench import latency_formats, latency_setup, onnx_latency
from gnv2.runtime.formats import FORMATS
from gnv2.runtime.loader import load_model
from gnv2.utils.fileio import atomic_write_text, make_dirs



def _trained_weights(folders, run_id):
    """The weights of a done row (best.pt, or a prune row's pruned.pt), from the first folder holding them."""
    for folder in folders:
        weights = row_weights(folder, read_row(Path(folder) / run_id))
        if weights is not None:
            return weights
    return None


def latency_targets(folders, layout, states) -> dict:
    """{run_id: {source, imgsz}} of the rows to time: done rows by their best.pt, profiled ones by model name."""
    targets = {}
    for run_id, state in states.items():
        imgsz = (state.get("profile") or {}).get("imgsz")
        if imgsz is None or state["status"] not in ("done", "profiled"):
            continue
        weights = _trained_weights(folders, run_id) if state["status"] == "done" else None
        if weights is not None:
            stat = weights.stat()
            source = {"weights": str(weights), "bytes": stat.st_size, "mtime_ns": stat.st_mtime_ns}
        else:  # profile-only, or a done row whose weights are gone: the architecture is what is timed
            source = {"model": state["model"], "nc": int(layout["nc"])}
        targets[run_id] = {"source": source, "imgsz": int(imgsz)}
    return targets


def _reusable(cached, setup, formats, targets) -> bool:
    rows = cached.get("rows") or {}
    return cached.get("setup") == setup and set(rows) == set(targets) and all(
        {k: rows[r].get(k) for k in ("source", "imgsz")} == t and ("error" in rows[r] or all(f in rows[r] for f in formats))
        for r, t in targets.items())


def _model_of(target, names):
    """The DetectionModel to export: the row's best.pt, or the zoo model built for the grid's classes."""
    source = target["source"]
    if "weights" in source:
        return load_model(source["weights"]).model
    return load_model(source["model"], names=names).model


def measure_latency(folders, out, int8=False, rounds=20, warmup=3, threads=None, log=print) -> dict:
    """Time every done/profiled row of ``folders`` (one process, interleaved) into ``out``/latency.json."""
    folders = [Path(f) for f in folders]
    layout, states = collect(folders)
    targets = latency_targets(folders, layout, states)
    formats = latency_formats(int8)
    setup = latency_setup(threads, rounds, warmup)
    cached = read_latency(out)
    if _reusable(cached, setup, formats, targets):
        result = dict(cached, formats=formats, rows={r: _only(v, formats) for r, v in cached["rows"].items()})
    else:
        models, rows = {}, {}
        for run_id, target in targets.items():
            rows[run_id] = dict(target)
            try:
                models[run_id] = (_model_of(target, layout["names"]), target["imgsz"])
            except Exception as e:  # noqa: BLE001 - this row has no latency; the others are still timed
                rows[run_id]["error"] = _one_line(e)
        if models:
            log(f"latency: exporting {len(models)} row(s) to {', '.join(formats)}, then {rounds} interleaved "
                f"rounds on {setup['threads']} thread(s)")
        t0 = time.time()
        for run_id, timed in onnx_latency(models, formats, threads=setup["threads"], runs=rounds,
                                          warmup=warmup).items():
            rows[run_id].update(timed)
        if models:
            log(f"latency: {len(models)} row(s) timed in {time.time() - t0:.0f} s (--no-latency skips this)")
        result = {"setup": setup, "formats": formats, "rows": rows}
    for run_id, row in result["rows"].items():
        if "error" in row:
            log(f"latency: {run_id}: {row['error']}")
    make_dirs(out)
    atomic_write_text(Path(out) / LATENCY_FILE, json.dumps(result, indent=1) + "\n")
    return result


def _only(row, formats):
    return {k: v for k, v in row.items() if k not in FORMATS or k in formats}
