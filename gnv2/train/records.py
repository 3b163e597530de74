"""The run folder: args.yaml, results.csv (one row per epoch), weights/, plots. Rank 0 only writes.

results.csv has the reference's columns first, in its order (``epoch, time, train/box_loss, ...,
metrics/precision(B), ..., val/box_loss, ..., lr/pg0..2``), so scripts written for its run folders read
ours; gnv2's own columns follow (the summed loss, fitness, each epoch's train and validation seconds).
``time`` is cumulative seconds of training and validation, as the reference's. A results.csv of the
previous layout (``P``, ``R``, ``mAP50``, ..., no ``time``) is read through ``upgrade_rows``, so such a
run still resumes (its rows rewritten in the new layout) and plots.

results.csv is rewritten atomically each epoch so that a killed run never leaves half a row, and a
resumed run drops rows of epochs its checkpoint had not finished.
"""

import csv
import io
from pathlib import Path

import yaml

from gnv2.train.checkpoint import plain
from gnv2.utils.fileio import atomic_write_text, make_dirs, next_run_dir  # noqa: F401 (next_run_dir: train's)

LOSS_NAMES = ("box", "cls", "dfl")
METRIC_COLUMNS = {"P": "metrics/precision(B)", "R": "metrics/recall(B)", "mAP50": "metrics/mAP50(B)",
                  "mAP50-95": "metrics/mAP50-95(B)"}  # previous layout's name -> the reference's
REFERENCE_COLUMNS = (
    ["epoch", "time"]
    + [f"train/{n}_loss" for n in LOSS_NAMES]
    + list(METRIC_COLUMNS.values())
    + [f"val/{n}_loss" for n in LOSS_NAMES]
    + ["lr/pg0", "lr/pg1", "lr/pg2"]
)
EXTRA_COLUMNS = ["train/total_loss", "fitness", "epoch_time_s", "val_time_s"]
COLUMNS = REFERENCE_COLUMNS + EXTRA_COLUMNS
LEGACY_COLUMNS = (  # the layout before the reference's names; still read (upgrade_rows)
    ["epoch"]
    + [f"train/{n}_loss" for n in LOSS_NAMES]
    + ["train/total_loss", "lr/pg0", "lr/pg1", "lr/pg2", "P", "R", "mAP50", "mAP50-95", "fitness"]
    + ["epoch_time_s", "val_time_s"]
    + [f"val/{n}_loss" for n in LOSS_NAMES]
)


def epoch_row(epoch, losses, lrs, metrics, fit, seconds, val_seconds) -> dict:
    """One results.csv row: train losses (mean over the epoch), learning rates, and, when the epoch was
    validated, P/R/mAP and the training loss on the validation split. ``time`` is added by RunFolder.append."""
    row = {"epoch": epoch, "epoch_time_s": seconds, "val_time_s": val_seconds, "fitness": fit}
    row.update({f"train/{n}_loss": float(v) for n, v in zip(LOSS_NAMES, losses)})
    row["train/total_loss"] = float(losses.sum())
    row.update({f"lr/pg{j}": lr for j, lr in enumerate(lrs)})
    if metrics is not None:
        row.update({METRIC_COLUMNS["P"]: metrics.precision, METRIC_COLUMNS["R"]: metrics.recall,
                    METRIC_COLUMNS["mAP50"]: metrics.map50, METRIC_COLUMNS["mAP50-95"]: metrics.map})
        if metrics.loss is not None:
            row.update({f"val/{n}_loss": float(v) for n, v in zip(LOSS_NAMES, metrics.loss)})
    return row


def _seconds(text) -> float:
    return float(text) if text not in (None, "") else 0.0


def upgrade_rows(rows) -> list:
    """Rows of either layout in the current one: legacy metric names renamed, a missing ``time`` summed
    from the epochs' train and validation seconds. Rows already in the current layout come back equal."""
    out, elapsed = [], 0.0
    for row in rows:
        row = {METRIC_COLUMNS.get(k.strip(), k.strip()): v for k, v in row.items() if k is not None}
        if row.get("time") in (None, ""):
            row["time"] = f"{elapsed + _seconds(row.get('epoch_time_s')) + _seconds(row.get('val_time_s')):.6g}"
        elapsed = _seconds(row["time"])
        out.append(row)
    return out


class RunFolder:
    def __init__(self, run_dir, enabled=True):
        self.dir = Path(run_dir)
        self.enabled = enabled
        if enabled:
            make_dirs(self.dir / "weights")

    @property
    def last(self) -> Path:
        return self.dir / "weights" / "last.pt"

    @property
    def best(self) -> Path:
        return self.dir / "weights" / "best.pt"

    @property
    def csv(self) -> Path:
        return self.dir / "results.csv"

    def write_args(self, cfg: dict):
        if self.enabled:
            atomic_write_text(self.dir / "args.yaml", yaml.safe_dump(plain(cfg), sort_keys=False))

    def rows(self) -> list:
        """results.csv's rows (as text) in the current layout, whichever layout the file has."""
        if not self.csv.is_file():
            return []
        with open(self.csv, newline="") as f:
            return upgrade_rows(csv.DictReader(f))

    def _write_rows(self, rows):
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
        atomic_write_text(self.csv, buf.getvalue())

    def append(self, row: dict):
        """Add an epoch's row; its ``time`` is the previous row's plus this epoch's train and val seconds."""
        if not self.enabled:
            return
        rows = self.rows()
        before = _seconds(rows[-1]["time"]) if rows else 0.0
        row = dict(row, time=before + row.get("epoch_time_s", 0.0) + row.get("val_time_s", 0.0))
        formatted = {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}
        self._write_rows(rows + [formatted])

    def start_fresh(self):
        """Remove an earlier run's per-epoch records (results.csv, distill.csv, metrics.json) from this folder,
        so a fresh run started into it with exist_ok neither continues its rows and time nor looks finished."""
        if self.enabled:
            for name in ("results.csv", "distill.csv", "metrics.json"):
                (self.dir / name).unlink(missing_ok=True)

    def truncate(self, finished_epochs: int):
        """Keep only rows of epochs 1..finished_epochs (what the resumed checkpoint had finished)."""
        if self.enabled and self.csv.is_file():
            self._write_rows([r for r in self.rows() if int(r["epoch"]) <= finished_epochs])
