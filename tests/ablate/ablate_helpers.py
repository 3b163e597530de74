"""Shared pieces of the ablation tests: a stand-in trainer with known numbers, a stand-in profiler,
grid writers and readers of the report files."""

import csv
import json
import random
import zlib
from pathlib import Path

import yaml

# The fake writes the previous results.csv layout (P, mAP50, ...), which gnv2 still reads; the grid itself
# reads only metrics.json (the new layout: tests/train/test_results_columns.py).
from gnv2.train.records import LEGACY_COLUMNS as COLUMNS


class FakeTrain:
    """Writes what gnv2.train writes (results.csv with the trainer's columns, args.yaml, weights/, and
    metrics.json once the last epoch is done) with non-trivial per-epoch numbers drawn from (model, seed),
    so report tests can check real values.

    ``crash_after`` = k: raise after writing epoch k (last.pt in place, as after a kill); ``fail`` = set
    of model names that raise at once.
    """

    def __init__(self, crash_after=None, fail=()):
        self.calls = []
        self.crash_after = crash_after
        self.fail = set(fail)

    def __call__(self, model, data, run_dir, resume=None, **settings):
        self.calls.append({"model": model, "run_dir": Path(run_dir), "resume": resume, "settings": settings})
        if model in self.fail:
            raise RuntimeError(f"simulated failure of {model}")
        run_dir = Path(resume).parent.parent if resume else Path(run_dir)
        if resume:
            args = yaml.safe_load((run_dir / "args.yaml").read_text())
        else:
            args = dict(settings, model=model, data=str(data), epochs=int(settings.get("epochs", 100)))
            (run_dir / "weights").mkdir(parents=True)
            (run_dir / "args.yaml").write_text(yaml.safe_dump(args))
        rows = read_csv(run_dir / "results.csv")
        rng = random.Random(zlib.crc32(f"{model}-{args.get('seed', 0)}".encode()))
        series = [(rng.uniform(0.1, 0.9), rng.uniform(0.3, 0.7)) for _ in range(args["epochs"])]
        for epoch in range(len(rows), args["epochs"]):
            m50, ratio = series[epoch]
            m = m50 * ratio
            rows.append({"epoch": epoch + 1, "P": f"{rng.uniform(0, 1):.6g}", "R": f"{rng.uniform(0, 1):.6g}",
                         "mAP50": f"{m50:.6g}", "mAP50-95": f"{m:.6g}", "fitness": f"{0.1 * m50 + 0.9 * m:.6g}"})
            write_csv(run_dir / "results.csv", rows)
            (run_dir / "weights" / "last.pt").write_bytes(b"x")
            (run_dir / "weights" / "best.pt").write_bytes(b"x")
            if self.crash_after and epoch + 1 == self.crash_after and not resume:
                raise RuntimeError("simulated crash after an epoch")
        write_metrics_json(run_dir, rows)
        return run_dir


class FakeProfiler:
    """profile_model's shape with numbers from the name; counts calls per (model, nc, imgsz)."""

    def __init__(self):
        self.calls = []

    def __call__(self, name, nc=2, imgsz=640):
        self.calls.append((name, nc, imgsz))
        h = zlib.crc32(name.encode())
        return {"model": name, "nc": nc, "imgsz": imgsz, "params": 1_000_000 + h % 9_000_000,
                "gflops": round(1 + (h % 997) / 10 * (imgsz / 640) ** 2, 4), "size_mb": round(2 + h % 311 / 10, 3),
                "layers": 1}


def read_csv(path):
    path = Path(path)
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write_csv(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def write_metrics_json(run_dir, rows):
    """The metrics.json of a finished run: its best epoch's numbers (by best_row), epochs and curve."""
    best = best_row(rows)
    summary = {"mAP50": float(best["mAP50"]), "mAP50-95": float(best["mAP50-95"]), "P": float(best["P"]),
               "R": float(best["R"]), "best_epoch": int(best["epoch"]), "epochs_done": len(rows),
               "curve": [float(r["mAP50"]) for r in rows]}
    (Path(run_dir) / "metrics.json").write_text(json.dumps(summary))


def write_grid(path, text):
    Path(path).write_text(text)
    return Path(path)


def best_row(rows):
    """The epoch best.pt keeps, computed independently of gnv2.ablate: max fitness, first to reach it."""
    best, fit = None, 0.0
    for r in rows:
        f = float(r["fitness"])
        if best is None or f > fit or fit == 0.0:
            best = r
        fit = max(fit, f)
    return best


def load_outputs(folder):
    folder = Path(folder)
    return {"md": (folder / "report.md").read_text(), "json": json.loads((folder / "results.json").read_text()),
            "csv": read_csv(folder / "results.csv")}


def table_cells(md, table):
    """{row label: [cells]} of one table in report.md."""
    lines = md.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"## {table}"))
    out, header = {}, None
    for line in lines[start + 1:]:
        if line.startswith("## "):
            break
        if not line.startswith("|") or line.startswith("|---"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
            out["__header__"] = cells
            continue
        out[cells[0].split(" (")[0].replace(" *(baseline)*", "")] = cells
    return out
