"""The grid with real training (gnv2.train) on synthetic barn data, tiny sizes: the must-shows of
`gnv2 ablate` — files that agree with each run's own metrics.json, a failing row beside a finished one,
a rerun that trains nothing, shards merged into the unsharded table, resume after a crash, and two
processes on one folder training each row exactly once."""

import json
import subprocess
import sys
import time

import pytest

from ablate_helpers import best_row, load_outputs, read_csv, table_cells, write_grid
from gnv2.ablate.api import ablate
from gnv2.ablate.profiles import ProfileCache
from gnv2.ablate.runner import train_with_gnv2
from gnv2.ablate.state import read_attempts, read_row

TRAIN = "{{epochs: {}, imgsz: 64, batch: 8, workers: 0, plots: false, conv_kernel: direct}}"  # runs compare to the bit
GRID = f"""name: tiny
title: Two tiny rows
baseline: v8n
train: {TRAIN.format(1)}
rows:
  - {{model: yolov8n, label: v8n}}
  - {{model: yolov5n, label: v5n}}
  - {{model: no-such-model, label: broken}}
"""
TWO = f"name: two\ntrain: {TRAIN.format(1)}\nrows: [yolov8n, yolov5n]\n"


class CountingTrain:
    def __init__(self):
        self.calls = []

    def __call__(self, model, data, run_dir, resume=None, **settings):
        self.calls.append((model, resume))
        return train_with_gnv2(model, data, run_dir, resume=resume, **settings)


def _quiet(*_):
    pass


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    from gnv2.datasets.synth import generate

    root = tmp_path_factory.mktemp("ablate_real")
    data = generate(root / "data", n=12, imgsz=64, seed=0, val_fraction=0.25)
    return root, data, write_grid(root / "tiny.yaml", GRID)


@pytest.fixture(scope="module")
def profiles(work):
    """One profile cache for the in-process runs of this module (each model is measured once)."""
    return ProfileCache(work[0] / "base" / "_profiles")


@pytest.fixture(scope="module")
def base(work, profiles):
    root, data, grid = work
    train = CountingTrain()
    result = ablate(grid, data=data, out=root / "base", train_fn=train, profiles=profiles, log=_quiet)
    return root / "base", result, train


def test_outputs_agree_with_each_other_and_each_runs_own_files(base):
    out, result, train = base
    assert [c[0] for c in train.calls] == ["yolov8n", "yolov5n"]
    files = load_outputs(out)
    for name in ("complexity.png", "curves_tiny.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    recs = {r["label"]: r for r in files["json"]}
    cells = table_cells(files["md"], "tiny")
    for label in ("v8n", "v5n"):
        rec = recs[label]
        own_dir = out / rec["run_id"] / "train"
        own = read_csv(own_dir / "results.csv")
        summary = json.loads((own_dir / "metrics.json").read_text())  # what the trainer wrote at the end
        assert len(own) == 1 and rec["epochs_done"] == summary["epochs_done"] == 1
        assert rec["best_epoch"] == summary["best_epoch"] == int(best_row(own)["epoch"])
        assert rec["curve"] == summary["curve"] == [float(r["metrics/mAP50(B)"]) for r in own]
        csv_row = next(r for r in files["csv"] if r["label"] == label)
        assert int(csv_row["params"]) == rec["params"] and cells[label][5].strip("*") == f"{rec['params'] / 1e6:.3f}"
        assert (own_dir / "weights" / "best.pt").is_file()
    assert result["drawn"]["curves"]["tiny"] == {k: recs[k]["curve"] for k in ("v8n", "v5n")}
    assert cells["v5n"][6] == f"{100 * (recs['v5n']['params'] - recs['v8n']['params']) / recs['v8n']['params']:+.2f}"


def test_a_finished_run_folder_is_adopted_with_the_numbers_of_its_metrics_json(work, base, profiles, tmp_path):
    """A one-epoch model scores 0.0 everywhere, so plant known numbers in each real run's metrics.json and
    mark the rows unfinished: the rerun adopts the run folders (no training) and reports exactly those
    numbers, while results.csv still says 0.0."""
    import shutil

    root, data, grid = work
    out = tmp_path / "copy"
    shutil.copytree(base[0], out)
    planted = {"v8n": (0.625, 0.375, 0.5, 0.25), "v5n": (0.4375, 0.1875, 0.75, 0.125)}
    for label, (m50, m, p, r) in planted.items():
        row_dir = out / f"tiny-{label}-s0"
        path = row_dir / "train" / "metrics.json"
        path.write_text(json.dumps(dict(json.loads(path.read_text()), **{"mAP50": m50, "mAP50-95": m, "P": p, "R": r})))
        (row_dir / "row.json").write_text(json.dumps(dict(read_row(row_dir), status="failed")))
    train = CountingTrain()
    result = ablate(grid, data=data, out=out, train_fn=train, profiles=profiles, log=_quiet)
    assert train.calls == []
    recs = {r["label"]: r for r in result["records"]}
    cells = table_cells((out / "report.md").read_text(), "tiny")
    for label, (m50, m, p, r) in planted.items():
        rec = recs[label]
        assert rec["status"] == "done"
        assert (rec["mAP50"], rec["mAP50-95"], rec["precision"], rec["recall"]) == (m50, m, p, r)
        assert cells[label][1].strip("*") == f"{100 * m50:.2f}" and cells[label][3].strip("*") == f"{100 * m:.2f}"
        assert "adopt finished run" in read_attempts(out / f"tiny-{label}-s0")[-2]
    assert cells["v5n"][2] == f"{100 * (0.4375 - 0.625) / 0.625:+.2f}"  # Δ% against the baseline row


def test_a_row_with_an_unknown_model_fails_while_the_others_complete(base):
    out, result, _ = base
    recs = {r["label"]: r for r in result["records"]}
    assert recs["v8n"]["status"] == recs["v5n"]["status"] == "done"
    assert recs["broken"]["status"] == "failed" and "unknown model 'no-such-model'" in recs["broken"]["error"]
    row = table_cells((out / "report.md").read_text(), "tiny")["broken"]
    assert row[-1].startswith("failed: UserError: unknown model 'no-such-model'")


def test_the_same_command_again_finishes_in_seconds_without_training(work, base):
    root, data, grid = work
    out = base[0]
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/train/**/*") if p.is_file()}
    train = CountingTrain()
    t0 = time.time()
    ablate(grid, data=data, out=out, train_fn=train, log=_quiet)
    assert time.time() - t0 < 20  # report and profile cache only; a training takes longer than this on 2 cores
    assert train.calls == []
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/train/**/*") if p.is_file()} == stamps
    for label in ("v8n", "v5n"):
        assert sum(" train " in line for line in read_attempts(out / f"tiny-{label}-s0")) == 1


def test_two_shards_merge_into_the_unsharded_table(work, base, profiles):
    from gnv2.cli import main

    root, data, grid = work
    for i in (1, 2):
        ablate(grid, data=data, out=root / f"shard{i}", shard=f"{i}/2", profiles=profiles, log=_quiet)
    assert sorted(p.name for p in (root / "shard1").glob("tiny-*")) == ["tiny-broken-s0", "tiny-v8n-s0"]
    assert sorted(p.name for p in (root / "shard2").glob("tiny-*")) == ["tiny-v5n-s0"]
    assert main(["ablate", "report", str(root / "shard1"), str(root / "shard2"), "--out", str(root / "merged"),
                 "--no-latency"]) == 0  # timed here, the merged report's latency could not equal the unsharded one's
    merged, unsharded = load_outputs(root / "merged"), load_outputs(base[0])
    assert merged["md"] == unsharded["md"]
    strip = lambda recs: [{k: v for k, v in r.items() if k != "train_seconds"} for r in recs]  # noqa: E731
    assert strip(merged["json"]) == strip(unsharded["json"])


def test_a_crashed_row_resumes_from_its_last_checkpoint(work, profiles, monkeypatch):
    from gnv2.train import trainer as trainer_mod

    root, data, _ = work
    grid = write_grid(root / "resume.yaml", f"name: res\ntrain: {TRAIN.format(2)}\nrows: [yolov8n]\n")
    original = trainer_mod.Trainer.after_epoch

    def crash_after_first_epoch(self, epoch, *a, **kw):
        original(self, epoch, *a, **kw)
        raise RuntimeError("simulated kill after epoch 1")

    monkeypatch.setattr(trainer_mod.Trainer, "after_epoch", crash_after_first_epoch)
    result = ablate(grid, data=data, out=root / "res", profiles=profiles, log=_quiet)
    row_dir = root / "res" / "res-yolov8n-s0"
    assert result["records"][0]["status"] == "failed"
    first = read_csv(row_dir / "train" / "results.csv")
    assert len(first) == 1
    monkeypatch.setattr(trainer_mod.Trainer, "after_epoch", original)
    epochs_run = []
    original_epoch = trainer_mod.Trainer.train_epoch
    monkeypatch.setattr(trainer_mod.Trainer, "train_epoch",
                        lambda self, epoch: epochs_run.append(epoch) or original_epoch(self, epoch))
    train = CountingTrain()
    result = ablate(grid, data=data, out=root / "res", train_fn=train, profiles=profiles, log=_quiet)
    assert train.calls == [("yolov8n", row_dir / "train" / "weights" / "last.pt")]
    assert epochs_run == [1]  # only the second epoch was trained again
    rows = read_csv(row_dir / "train" / "results.csv")
    assert [r["epoch"] for r in rows] == ["1", "2"] and rows[0] == first[0]
    state = read_row(row_dir)
    assert state["status"] == "done" and state["trainings"] == 2
    assert "train resume" in read_attempts(row_dir)[2]


def test_two_processes_on_one_folder_train_each_row_once(work):
    root, data, _ = work
    grid = write_grid(root / "two.yaml", TWO)
    out = root / "together"
    cmd = [sys.executable, "-m", "gnv2", "ablate", "--grid", str(grid), "--data", str(data), "--out", str(out),
           "--no-latency"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for _ in range(2)]
    logs = [p.communicate(timeout=600)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], logs
    pids = {str(p.pid) for p in procs}
    for run_id in ("two-yolov8n-s0", "two-yolov5n-s0"):
        trains = [line for line in read_attempts(out / run_id) if " train " in line]
        assert len(trains) == 1, read_attempts(out / run_id)
        assert trains[0].split("pid=")[1].split()[0] in pids
        assert read_row(out / run_id)["trainings"] == 1
        assert len(read_csv(out / run_id / "train" / "results.csv")) == 1
    recs = json.loads((out / "results.json").read_text())
    assert [r["status"] for r in recs] == ["done", "done"]
