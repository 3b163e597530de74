"""The grid's report, rebuilt from row folders alone: report.md (the paper's table layout), results.csv,
results.json, curves_<table>.png, complexity.png and tradeoff.png.

Several folders (the shards of one grid, or grids run apart) merge into one report: tables are joined
by name, rows by label, and for a row found in several folders the most finished state wins (done >
failed > running > interrupted > profiled). Nothing that depends on where or when it ran goes into
report.md, so a merged report equals the unsharded one, except the latency columns: those are read
from the report folder's own latency.json (``gnv2.ablate.latency``), timed on one machine, which the
note under each table names.
"""

import csv
import io
import json
import re
import statistics
from pathlib import Path

from gnv2.ablate.lock import RowLock, read_holder
from gnv2.ablate.plots import plot_complexity, plot_curves, plot_tradeoff
from gnv2.ablate.state import GRID_FILE, read_latency, read_row
from gnv2.ablate.tables import COLUMNS, LATENCY_KEYS, METRIC_KEYS, delta_table, latency_note, latency_values
from gnv2.train.config import resolve_config
from gnv2.utils.errors import ConfigError, UserError
from gnv2.utils.fileio import atomic_write_text, make_dirs

STATUS_RANK = {"done": 5, "failed": 4, "running": 3, "interrupted": 2, "profiled": 1}
CSV_FIELDS = ["table", "label", "model", "seed", "run_id", "status", "baseline", "params", "gflops", "size_mb",
              "mAP50", "mAP50-95", "precision", "recall", "best_epoch", "epochs_done", "epochs", "imgsz", "nc",
              "train_seconds", "teacher", "prune_gflops", *LATENCY_KEYS, "error"]


# ------------------------------------------------------------------------------------------ collect
def _read_layout(folder: Path) -> dict:
    path = Path(folder) / GRID_FILE
    if not path.is_file():
        raise UserError(f"{folder}: not an ablation folder (no {GRID_FILE}); give the --out of a gnv2 ablate run")
    return json.loads(path.read_text())


def merge_layouts(layouts, sources) -> dict:
    merged = {"seeds": max(g["seeds"] for g in layouts), "nc": layouts[0]["nc"], "names": layouts[0]["names"],
              "tables": []}
    by_name = {}
    for g, src in zip(layouts, sources):
        for t in g["tables"]:
            have = by_name.get(t["name"])
            if have is None:
                by_name[t["name"]] = dict(t, rows=[dict(r) for r in t["rows"]])
                merged["tables"].append(by_name[t["name"]])
                continue
            if have["baseline"] != t["baseline"]:
                raise ConfigError(f"{src}: table {t['name']!r} has baseline {t['baseline']!r}, another folder "
                                  f"has {have['baseline']!r}; these are not shards of one grid")
            rows = {r["label"]: r for r in have["rows"]}
            for r in t["rows"]:
                if r["label"] not in rows:
                    have["rows"].append(dict(r))
                else:
                    rows[r["label"]]["runs"] = list(dict.fromkeys(rows[r["label"]]["runs"] + r["runs"]))
    return merged


def _effective_status(state: dict, row_dir: Path) -> str:
    status = state.get("status", "pending")
    if status == "running":
        lock = RowLock(row_dir / "lock")
        holder = read_holder(lock.path)
        if holder is None or lock.is_stale(holder):
            return "interrupted"
    return status


def collect(folders):
    """(merged layout, {run_id: state}) over ``folders``."""
    folders = [Path(f) for f in folders]
    layout = merge_layouts([_read_layout(f) for f in folders], folders)
    states = {}
    for table in layout["tables"]:
        for row in table["rows"]:
            for run_id in row["runs"]:
                for folder in folders:
                    state = read_row(folder / run_id)
                    if not state:
                        continue
                    state["status"] = _effective_status(state, folder / run_id)
                    best = states.get(run_id)
                    if best is None or STATUS_RANK.get(state["status"], 0) > STATUS_RANK.get(best["status"], 0):
                        states[run_id] = state
    return layout, states


# ------------------------------------------------------------------------------------------ records
def _seed_of(run_id: str):
    m = re.search(r"-s(\d+)$", run_id)
    return int(m.group(1)) if m else None


def records(layout, states, latency=None) -> list:
    """One flat record per (table, row, seed): what results.csv / results.json hold.

    ``latency`` is the report folder's latency.json; a row takes its numbers only while its status is
    the one they were timed in (done or profiled).
    """
    timed = (latency or {}).get("rows") or {}
    out = []
    for table in layout["tables"]:
        for row in table["rows"]:
            for run_id in row["runs"]:
                st = states.get(run_id, {})
                prof, met = st.get("profile") or {}, st.get("metrics") or {}
                settings = resolve_config(**st["settings"]) if st.get("settings") else {}
                out.append({
                    "table": table["name"], "label": row["label"], "model": row["model"],
                    "seed": st.get("seed", _seed_of(run_id)), "run_id": run_id,
                    "status": st.get("status", "pending"), "baseline": row["label"] == table["baseline"],
                    "params": prof.get("params"), "gflops": prof.get("gflops"), "size_mb": prof.get("size_mb"),
                    "mAP50": met.get("mAP50"), "mAP50-95": met.get("mAP50-95"),
                    "precision": met.get("precision"), "recall": met.get("recall"),
                    "best_epoch": met.get("best_epoch"), "epochs_done": met.get("epochs_done"),
                    "epochs": settings.get("epochs"), "imgsz": prof.get("imgsz", settings.get("imgsz")),
                    "nc": prof.get("nc", st.get("nc")), "train_seconds": st.get("train_seconds"),
                    "teacher": row.get("teacher"), "prune_gflops": (row.get("prune") or {}).get("gflops"),
                    "error": st.get("error"), "curve": met.get("curve") or [],
                    **latency_values(timed.get(run_id) if st.get("status") in ("done", "profiled") else None),
                })
    return out


def _display_model(model: str) -> str:
    return Path(model).stem if model.endswith((".yaml", ".yml")) else model


def _aggregate(values):
    """(mean, std or None) of the present values; std only with two or more."""
    vals = [v for v in values if v is not None]
    if not vals:
        return None
    return statistics.fmean(vals), (statistics.stdev(vals) if len(vals) > 1 else None)


def _status_cell(recs) -> str:
    statuses = [r["status"] for r in recs]
    errors = [r["error"] for r in recs if r["status"] == "failed" and r["error"]]
    text = statuses[0] if len(set(statuses)) == 1 else f"{statuses.count('done')}/{len(statuses)} done"
    if errors:
        err = errors[0] if len(errors[0]) <= 160 else errors[0][:157] + "..."
        text = f"{text}: {err}" if text == "failed" else f"{text}; failed: {err}"
    return text.replace("|", "\\|")


def table_entries(table, recs) -> list:
    """Per grid row: label, model, baseline flag, status text and {column: (mean, std)}."""
    entries = []
    for row in table["rows"]:
        mine = [r for r in recs if r["table"] == table["name"] and r["label"] == row["label"]]
        entries.append({
            "label": row["label"], "model": row["model"], "baseline": row["label"] == table["baseline"],
            "status": _status_cell(mine),
            "values": {key: _aggregate([r[key] for r in mine]) for key, *_ in COLUMNS},
        })
    return entries


def _unique(values) -> str:
    vals = sorted({v for v in values if v is not None})
    return "/".join(str(v) for v in vals) if vals else "—"


def format_table(table, recs, seeds, latency=None) -> str:
    entries = table_entries(table, recs)
    mine = [r for r in recs if r["table"] == table["name"]]
    trained = any(e["values"][k] is not None for e in entries for k in METRIC_KEYS)
    measured = lambda key: any(e["values"][key] is not None for e in entries)  # noqa: E731
    cols = [c for c in COLUMNS if (trained if c[0] in METRIC_KEYS else measured(c[0]) if c[0] in LATENCY_KEYS
                                   else True)]
    base = next(e for e in entries if e["baseline"])
    title = table["name"] if table["title"] == table["name"] else f"{table['name']}: {table['title']}"
    facts = [f"baseline {_display_model(base['model'])}", f"nc {_unique(r['nc'] for r in mine)}",
             f"imgsz {_unique(r['imgsz'] for r in mine)}"]
    if trained:
        facts += [f"epochs {_unique(r['epochs'] for r in mine)}",
                  f"{seeds} seed{'s' if seeds > 1 else ''}" + (" (mean ± std)" if seeds > 1 else "")]
    else:
        failed = sum(r["status"] == "failed" for r in mine)  # not "complexity only" when training was meant
        facts.append(f"not trained: {failed} of {len(mine)} runs failed (their errors are in the status column)"
                     if failed else "complexity only (not trained)")
    rows = [((e["label"] if e["label"] == e["model"] else f"{e['label']} ({_display_model(e['model'])})")
             + (" *(baseline)*" if e["baseline"] else ""), e["values"], e["baseline"]) for e in entries]
    lines = [f"## {title}", "", " · ".join(facts), ""]
    lines += delta_table(rows, cols, base["values"], status=[e["status"] for e in entries])
    if latency and any(c[0] in LATENCY_KEYS for c in cols):
        lines += ["", latency_note(latency["setup"], latency["formats"], _unique(r["imgsz"] for r in mine))]
    return "\n".join(lines)


def format_report(layout, recs, latency=None) -> str:
    counts = {}
    for r in recs:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    summary = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    parts = ["# Ablation report", "", f"{len(recs)} runs: {summary}.", ""]
    for table in layout["tables"]:
        parts += [format_table(table, recs, layout["seeds"], latency), ""]
    parts += ["Δ% is the relative change against the table's baseline. Bold: the best value of a column "
              "(highest mAP, lowest params / GFLOPs / size / latency). mAP is that of each run's best epoch on "
              "the val split (the epoch best.pt keeps), read from the run's own metrics.json; GFLOPs are at the "
              "table's imgsz; size is the FP16 weights file; latency is the model call of the ONNX export "
              "(a trained row's best.pt, a profile-only row's zoo model) without pre- and post-processing.", ""]
    return "\n".join(parts)


# ------------------------------------------------------------------------------------------ write
def _csv_text(recs) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for r in recs:
        writer.writerow({k: ("" if r[k] is None else r[k]) for k in CSV_FIELDS})
    return buf.getvalue()


def curve_series(table, recs) -> list:
    """[(label, mean val mAP50 per epoch over the row's seeds)] for one table."""
    series = []
    for row in table["rows"]:
        curves = [r["curve"] for r in recs if r["table"] == table["name"] and r["label"] == row["label"] and r["curve"]]
        if not curves:
            continue
        n = max(len(c) for c in curves)
        ys = []
        for i in range(n):
            vals = [c[i] for c in curves if i < len(c) and c[i] is not None]
            ys.append(statistics.fmean(vals) if vals else None)
        series.append((row["label"], ys))
    return series


def complexity_models(recs) -> list:
    seen = {}
    for r in recs:
        name = _display_model(r["model"])
        if r["params"] is not None and name not in seen:
            seen[name] = (name, r["params"], r["gflops"])
    return list(seen.values())


def tradeoff_points(layout, recs) -> list:
    """One point per distinct run group (a row's seeds averaged; a run shared by tables counted once):
    {label, mAP50-95, latency_ms, gflops}, from done rows, or from profiled rows when none is done."""
    points, seen = {"done": [], "profiled": []}, set()
    for table in layout["tables"]:
        for row in table["rows"]:
            if tuple(row["runs"]) in seen:
                continue
            seen.add(tuple(row["runs"]))
            mine = [r for r in recs if r["table"] == table["name"] and r["label"] == row["label"]]
            for status in points:
                picked = [r for r in mine if r["status"] == status]
                if picked:
                    mean = {k: _aggregate([r[k] for r in picked]) for k in ("mAP50-95", "latency_ms", "gflops")}
                    points[status].append({"label": row["label"], **{k: v[0] if v else None for k, v in mean.items()}})
    return points["done"] or [p for p in points["profiled"] if p["latency_ms"] is not None]


def write_report(folders, out) -> dict:
    """Write the six report files into ``out`` from ``folders``; returns paths and what was drawn."""
    out = Path(out)
    make_dirs(out)
    lock = RowLock(out / "_report.lock", stale_after=120.0, heartbeat=0)
    if not lock.wait(timeout=300):
        raise UserError(f"{lock.path} is held by {read_holder(lock.path)}; remove it if that process is gone")
    try:
        layout, states = collect(folders)
        latency = read_latency(out)
        recs = records(layout, states, latency)
        atomic_write_text(out / "report.md", format_report(layout, recs, latency))
        atomic_write_text(out / "results.csv", _csv_text(recs))
        atomic_write_text(out / "results.json", json.dumps(recs, indent=1) + "\n")
        drawn = {"curves": {}, "complexity": None, "tradeoff": None}
        for table in layout["tables"]:
            series = curve_series(table, recs)
            if series:
                drawn["curves"][table["name"]] = plot_curves(f"{table['name']}: {table['title']}", series,
                                                             out / f"curves_{table['name']}.png")
        models = complexity_models(recs)
        if models:
            drawn["complexity"] = plot_complexity(models, out / "complexity.png")
        points = tradeoff_points(layout, recs)
        if points:
            drawn["tradeoff"] = plot_tradeoff(points, out / "tradeoff.png", cpu=(latency.get("setup") or {}).get("cpu"))
    finally:
        lock.release()
    return {"report": out / "report.md", "records": recs, "drawn": drawn}
