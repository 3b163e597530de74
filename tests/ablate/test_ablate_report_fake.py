"""The runner and report with a stand-in trainer (known, non-trivial numbers): the files agree with each
other and with each row's results.csv, Δ% and bold are right, seeds give mean ± std, rows resume,
fail, conflict and merge as documented, and --profile-only measures each distinct model once."""

import json
import statistics
from pathlib import Path

import pytest

from ablate_helpers import FakeProfiler, FakeTrain, best_row, load_outputs, read_csv, table_cells, write_grid
from gnv2.ablate.api import ablate
from gnv2.ablate.profiles import ProfileCache
from gnv2.ablate.report import write_report
from gnv2.ablate.state import read_attempts, read_row

BASELINES = {"table3": "yolov8s", "table4": "yolov8s-ghostnetv2", "table5": "yolov8s-ghostnetv2-cbam",
             "table6": "yolov8s"}

GRID = """
tables:
  - name: t1
    title: First
    baseline: b
    train: {epochs: 4, imgsz: 64}
    rows:
      - {model: base-model, label: b}
      - {model: other-model, label: o}
      - {model: third-model, label: th}
  - name: t2
    train: {epochs: 4, imgsz: 64}
    rows: [other-model, fourth-model]
"""


@pytest.fixture
def data(tmp_path):
    from gnv2.datasets.synth import generate

    return generate(tmp_path / "data", n=6, imgsz=64, seed=0, val_fraction=0.5)


def _run(tmp_path, data, out="out", train=None, grid=GRID, **kw):
    g = write_grid(tmp_path / "grid.yaml", grid)
    train = train or FakeTrain()
    result = ablate(g, data=data, out=tmp_path / out, train_fn=train,
                    profiles=kw.pop("profiles", None) or ProfileCache(profiler=FakeProfiler()),
                    log=lambda *_: None, **kw)
    return result, train


def test_report_csv_json_and_pngs_agree_with_each_rows_results_csv(tmp_path, data):
    result, train = _run(tmp_path, data)
    out = tmp_path / "out"
    assert len(train.calls) == 4  # other-model with the same settings is trained once for both tables
    files = load_outputs(out)
    for name in ("complexity.png", "curves_t1.png", "curves_t2.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    recs = files["json"]
    assert [(r["table"], r["label"]) for r in recs] == [("t1", "b"), ("t1", "o"), ("t1", "th"),
                                                        ("t2", "other-model"), ("t2", "fourth-model")]
    assert recs[1]["run_id"] == recs[3]["run_id"] == "t1-o-s0"
    for rec, row in zip(recs, files["csv"]):
        assert row["run_id"] == rec["run_id"] and row["status"] == rec["status"] == "done"
        for key in ("mAP50", "mAP50-95", "params", "gflops", "size_mb", "precision", "recall"):
            assert float(row[key]) == pytest.approx(rec[key], rel=1e-12)
        own = read_csv(out / rec["run_id"] / "train" / "results.csv")
        best = best_row(own)
        assert rec["mAP50"] == float(best["mAP50"]) and rec["mAP50-95"] == float(best["mAP50-95"])
        assert rec["best_epoch"] == int(best["epoch"])
        assert rec["curve"] == [float(r["mAP50"]) for r in own]
    # the curves figure shows exactly those numbers, one line per row
    assert result["drawn"]["curves"]["t1"] == {r["label"]: r["curve"] for r in recs[:3]}
    assert result["drawn"]["complexity"]["params_m"] == pytest.approx(
        [r["params"] / 1e6 for r in recs[:3]] + [recs[4]["params"] / 1e6])
    # report.md cells are the JSON values, with Δ% against the baseline and the best value in bold
    cells = table_cells(files["md"], "t1")
    header = cells["__header__"]
    assert header[:5] == ["model", "mAP50 (%)", "Δ%", "mAP50-95 (%)", "Δ%"]
    base = recs[0]
    for rec in recs[:3]:
        row = cells[rec["label"]]
        for key, col, higher in (("mAP50", 1, True), ("mAP50-95", 3, True), ("params", 5, False)):
            shown = f"{100 * rec[key]:.2f}" if key != "params" else f"{rec[key] / 1e6:.3f}"
            values = [r[key] for r in recs[:3]]
            is_best = rec[key] == (max(values) if higher else min(values))
            assert row[col] == (f"**{shown}**" if is_best else shown)
            expected_delta = "—" if rec is base else f"{100 * (rec[key] - base[key]) / base[key]:+.2f}"
            assert row[col + 1] == expected_delta
        assert row[-1] == "done"


def test_rerun_trains_nothing_and_changes_nothing(tmp_path, data):
    _run(tmp_path, data)
    out = tmp_path / "out"
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/train/**/*") if p.is_file()}
    before = load_outputs(out)
    _, again = _run(tmp_path, data)
    assert again.calls == []
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/train/**/*") if p.is_file()} == stamps
    assert load_outputs(out) == before
    for run_id in {r["run_id"] for r in before["json"]}:
        assert sum(" train " in line for line in read_attempts(out / run_id)) == 1


def test_failed_row_is_recorded_and_the_grid_goes_on(tmp_path, data):
    result, train = _run(tmp_path, data, train=FakeTrain(fail={"third-model"}))
    recs = {r["label"]: r for r in result["records"]}
    assert recs["th"]["status"] == "failed"
    assert recs["th"]["error"] == "RuntimeError: simulated failure of third-model"
    assert all(recs[k]["status"] == "done" for k in ("b", "o", "fourth-model"))
    assert "Traceback" in (tmp_path / "out" / "t1-th-s0" / "error.txt").read_text()
    row = table_cells((tmp_path / "out" / "report.md").read_text(), "t1")["th"]
    assert row[-1] == "failed: RuntimeError: simulated failure of third-model" and row[1] == "—"
    # a rerun retries only the failed row
    _, again = _run(tmp_path, data)
    assert [c["model"] for c in again.calls] == ["third-model"]
    assert read_row(tmp_path / "out" / "t1-th-s0")["status"] == "done"


def test_unfinished_row_resumes_from_its_last_checkpoint(tmp_path, data):
    grid = "name: r\ntrain: {epochs: 3}\nrows: [base-model]\n"
    result, first = _run(tmp_path, data, grid=grid, train=FakeTrain(crash_after=1))
    row_dir = tmp_path / "out" / "r-base-model-s0"
    assert result["records"][0]["status"] == "failed"
    epoch1 = read_csv(row_dir / "train" / "results.csv")
    assert len(epoch1) == 1
    _, second = _run(tmp_path, data, grid=grid)
    assert len(second.calls) == 1
    assert second.calls[0]["resume"] == row_dir / "train" / "weights" / "last.pt"
    rows = read_csv(row_dir / "train" / "results.csv")
    assert [r["epoch"] for r in rows] == ["1", "2", "3"] and rows[0] == epoch1[0]
    state = read_row(row_dir)
    assert state["status"] == "done" and state["attempts"] == 2 and state["trainings"] == 2
    log = read_attempts(row_dir)
    assert "train fresh" in log[0] and "failed" in log[1] and "train resume" in log[2] and log[3].endswith("done")


def test_changed_settings_are_not_silently_mixed_with_old_results(tmp_path, data):
    grid = "name: c\ntrain: {epochs: 2}\nrows: [base-model]\n"
    _run(tmp_path, data, grid=grid)
    result, train = _run(tmp_path, data, grid=grid, epochs=3)
    assert train.calls == []
    rec = result["records"][0]
    assert rec["status"] == "failed" and "epochs 2 -> 3" in rec["error"]
    result, train = _run(tmp_path, data, grid=grid)  # back to the settings it was trained with
    assert train.calls == [] and result["records"][0]["status"] == "done"


def test_a_run_folder_trained_outside_the_grid_is_adopted(tmp_path, data):
    """e.g. one large row trained with torchrun into DIR/<row>/train: the grid records it without training."""
    grid = "name: a\ntrain: {epochs: 2}\nrows: [base-model]\n"
    FakeTrain()("base-model", data, tmp_path / "out" / "a-base-model-s0" / "train", epochs=2)
    result, train = _run(tmp_path, data, grid=grid)
    assert train.calls == [] and result["records"][0]["status"] == "done"
    assert "adopt" in read_attempts(tmp_path / "out" / "a-base-model-s0")[0]


def test_seeds_give_mean_and_std(tmp_path, data):
    result, train = _run(tmp_path, data, seeds=3)
    assert len(train.calls) == 12
    recs = [r for r in result["records"] if r["table"] == "t1" and r["label"] == "o"]
    assert [r["seed"] for r in recs] == [0, 1, 2]
    assert len({r["mAP50"] for r in recs}) == 3
    cell = table_cells((tmp_path / "out" / "report.md").read_text(), "t1")["o"][1].strip("*")
    vals = [100 * r["mAP50"] for r in recs]
    assert cell == f"{statistics.fmean(vals):.2f} ± {statistics.stdev(vals):.2f}"
    assert "3 seeds (mean ± std)" in (tmp_path / "out" / "report.md").read_text()


def test_merge_prefers_the_most_finished_state(tmp_path, data):
    _run(tmp_path, data, out="a", train=FakeTrain(fail={"base-model"}))
    _run(tmp_path, data, out="b")
    written = write_report([tmp_path / "a", tmp_path / "b"], tmp_path / "m")
    assert {r["status"] for r in written["records"]} == {"done"}
    assert load_outputs(tmp_path / "m")["md"] == load_outputs(tmp_path / "b")["md"]


def test_profile_only_paper_grid_measures_each_distinct_model_once(tmp_path):
    from gnv2.ablate.grid import PAPER_GRID as paper, load_grid

    tables = {t.name: [r.model for r in t.rows] for t in load_grid(paper).tables}
    profiler = FakeProfiler()
    result = ablate(paper, out=tmp_path / "p", profile_only=True, profiles=ProfileCache(tmp_path / "p" / "_profiles",
                    profiler=profiler), log=lambda *_: None)
    distinct = {m for ms in tables.values() for m in ms}
    assert sorted(c[0] for c in profiler.calls) == sorted(distinct)
    assert {c[1:] for c in profiler.calls} == {(2, 640)}
    md = (tmp_path / "p" / "report.md").read_text()
    for table, models in tables.items():
        cells = table_cells(md, table)
        assert cells["__header__"] == ["model", "params (M)", "Δ%", "GFLOPs", "Δ%", "size (MB)", "Δ%", "status"]
        base = profiler(BASELINES[table])
        for m in models:
            p = profiler(m)
            assert cells[m][1].strip("*") == f"{p['params'] / 1e6:.3f}"
            assert cells[m][3].strip("*") == f"{p['gflops']:.3f}"
            assert cells[m][5].strip("*") == f"{p['size_mb']:.2f}"
            if m != base["model"]:
                assert cells[m][2] == f"{100 * (p['params'] - base['params']) / base['params']:+.2f}"
                assert cells[m][4] == f"{100 * (p['gflops'] - base['gflops']) / base['gflops']:+.2f}"
    recs = json.loads((tmp_path / "p" / "results.json").read_text())
    assert len(recs) == 20 and {r["status"] for r in recs} == {"profiled"}
    assert all(r["mAP50"] is None for r in recs)
    # a second process on the same folder reads the measurements back instead of profiling again
    again = FakeProfiler()
    ablate(paper, out=tmp_path / "p", profile_only=True, profiles=ProfileCache(tmp_path / "p" / "_profiles",
           profiler=again), log=lambda *_: None)
    assert again.calls == []


def test_a_row_held_by_another_process_is_waited_for_then_taken(tmp_path, data):
    """A lock held elsewhere (e.g. a requeued job's dead predecessor until its lock goes stale) is retried."""
    import threading

    from gnv2.ablate.grid import load_grid
    from gnv2.ablate.lock import RowLock
    from gnv2.ablate.plan import expand
    from gnv2.ablate.runner import GridRunner

    runs, _ = expand(load_grid(write_grid(tmp_path / "g.yaml", "name: w\ntrain: {epochs: 2}\nrows: [m1, m2]\n")))
    other = RowLock(tmp_path / "out" / "w-m1-s0" / "lock", heartbeat=0)
    assert other.acquire()
    released = []
    timer = threading.Timer(0.5, lambda: (other.release(), released.append(True)))
    timer.start()
    train = FakeTrain()
    runner = GridRunner(tmp_path / "out", data=data, train_fn=train,
                        profiles=ProfileCache(profiler=FakeProfiler()), log=lambda *_: None)
    outcomes = runner.run(runs, poll=0.1)
    timer.join()
    assert outcomes == {"w-m1-s0": "done", "w-m2-s0": "done"}
    assert [c["model"] for c in train.calls] == ["m2", "m1"]  # m1 only once its holder let go
