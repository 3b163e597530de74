"""A row's folder DIR/<run_id>/: row.json (status, settings, profile, metrics), attempts.log, lock, train/.

row.json is rewritten atomically, so a killed process leaves the last good state; attempts.log is the
append-only history a person (or a test) reads to see who trained what, when.
"""

import json
import os
import time
from pathlib import Path

from gnv2.ablate.lock import HOST
from gnv2.utils.errors import WriteError
from gnv2.utils.fileio import atomic_write_text

ROW_FILE = "row.json"
GRID_FILE = "grid.json"  # DIR/grid.json: the tables and their row ids (see plan.layout_json)
LATENCY_FILE = "latency.json"  # DIR/latency.json: every row's CPU latency, timed in one process (latency.py)
TRAIN_DIR = "train"
# settings that do not change the numbers: a rerun on another device is the same experiment
NEUTRAL_SETTINGS = ("device", "workers", "cache_dir", "plots")


def fingerprint(model, data, settings, recipe=None) -> dict:
    """What makes two trainings the same experiment; ``recipe`` (teacher, prune) only where a row has one."""
    kept = {k: v for k, v in sorted(settings.items()) if k not in NEUTRAL_SETTINGS}
    out = {"model": str(model), "data": None if data is None else str(Path(data).resolve()), "settings": kept}
    return dict(out, **recipe) if recipe else out


def row_weights(folder, state):
    """The weights a done row stands for, absolute: its ``weights`` (a prune row's pruned.pt) or its run's
    best.pt, both relative to the grid folder ``folder`` unless absolute; None when not done or gone."""
    if state.get("status") != "done" or not (state.get("weights") or state.get("run_dir")):
        return None
    weights = Path(folder) / (state.get("weights") or Path(state["run_dir"]) / "weights" / "best.pt")
    return weights.resolve() if weights.is_file() else None


def read_row(row_dir: Path) -> dict:
    path = Path(row_dir) / ROW_FILE
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except ValueError:
        return {}


def write_row(row_dir: Path, state: dict):
    atomic_write_text(Path(row_dir) / ROW_FILE, json.dumps(state, indent=1, default=str) + "\n")


def log_attempt(row_dir: Path, event: str):
    """One line per event ('train fresh', 'train resume', 'done', 'failed ...'); O_APPEND lines do not interleave."""
    stamp = time.strftime("%Y-%m-%dT%H:%M:%S")
    line = f"{stamp} host={HOST} pid={os.getpid()} {event}\n"
    path = Path(row_dir) / "attempts.log"
    try:
        with open(path, "a") as f:
            f.write(line)
    except OSError as e:  # a full disk mid-grid: one line naming the log, not a traceback
        raise WriteError(path, e) from None


def read_latency(folder: Path) -> dict:
    """DIR/latency.json ({} when absent or unreadable: the report then has no latency columns)."""
    try:
        return json.loads((Path(folder) / LATENCY_FILE).read_text())
    except (OSError, ValueError):
        return {}


def read_attempts(row_dir: Path) -> list:
    path = Path(row_dir) / "attempts.log"
    return path.read_text().splitlines() if path.is_file() else []


# ----------------------------------------------------------------------------------- metrics.json
def read_run_metrics(run_dir: Path) -> dict:
    """The numbers of a finished run, from the metrics.json its training wrote ({} before it finished).

    mAP50/mAP50-95/P/R are those of best.pt (the best epoch by the trainer's own rule); ``curve`` is val
    mAP50 per epoch (None where an epoch was not validated).
    """
    path = Path(run_dir) / "metrics.json"
    try:
        m = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return {"mAP50": m["mAP50"], "mAP50-95": m["mAP50-95"], "precision": m["P"], "recall": m["R"],
            "best_epoch": m["best_epoch"], "epochs_done": m["epochs_done"], "curve": m["curve"]}
