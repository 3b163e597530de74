"""The run folder: args.yaml, results.csv (one row per epoch), weights/, plots. Rank 0 only writes.

results.csv is rewritten atomically each epoch so that a killed run never leaves half a row, and a
resumed run drops rows of epochs its checkpoint had not finished.
"""

import csv
import io
from pathlib import Path

import yaml

from gnv2.train.checkpoint import plain
from gnv2.utils.fileio import atomic_write_text, make_dirs

LOSS_NAMES = ("box", "cls", "dfl")
COLUMNS = (
    ["epoch"]
    + [f"train/{n}_loss" for n in LOSS_NAMES]
    + ["train/total_loss", "lr/pg0", "lr/pg1", "lr/pg2", "P", "R", "mAP50", "mAP50-95", "fitness"]
    + ["epoch_time_s", "val_time_s"]
    + [f"val/{n}_loss" for n in LOSS_NAMES]
)


def epoch_row(epoch, losses, lrs, metrics, fit, seconds, val_seconds) -> dict:
    """One results.csv row: train losses (mean over the epoch), learning rates, and, when the epoch was
    validated, P/R/mAP and the training loss on the validation split."""
    row = {"epoch": epoch, "epoch_time_s": seconds, "val_time_s": val_seconds, "fitness": fit}
    row.update({f"train/{n}_loss": float(v) for n, v in zip(LOSS_NAMES, losses)})
    row["train/total_loss"] = float(losses.sum())
    row.update({f"lr/pg{j}": lr for j, lr in enumerate(lrs)})
    if metrics is not None:
        row.update({"P": metrics.precision, "R": metrics.recall, "mAP50": metrics.map50, "mAP50-95": metrics.map})
        if metrics.loss is not None:
            row.update({f"val/{n}_loss": float(v) for n, v in zip(LOSS_NAMES, metrics.loss)})
    return row


def next_run_dir(out, name, exist_ok=False) -> Path:
    """out/name, or out/name2, out/name3, ... when it already exists."""
    base = Path(out) / name
    if exist_ok or not base.exists():
        return base
    n = 2
    while (Path(out) / f"{name}{n}").exists():
        n += 1
    return Path(out) / f"{name}{n}"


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
        if not self.csv.is_file():
            return []
        with open(self.csv, newline="") as f:
            return list(csv.DictReader(f))

    def _write_rows(self, rows):
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
        atomic_write_text(self.csv, buf.getvalue())

    def append(self, row: dict):
        if not self.enabled:
            return
        formatted = {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}
        self._write_rows(self.rows() + [formatted])

    def truncate(self, finished_epochs: int):
        """Keep only rows of epochs 1..finished_epochs (what the resumed checkpoint had finished)."""
        if self.enabled and self.csv.is_file():
            self._write_rows([r for r in self.rows() if int(r["epoch"]) <= finished_epochs])
