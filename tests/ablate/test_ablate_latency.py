"""Latency in every report: each done row's CPU latency (timed from its own best.pt, every row in one
process) is in report.md, results.csv and results.json, named under the table with its CPU; tradeoff.png
shows mAP50-95 against it and against GFLOPs with the Pareto front; a rerun reads the timings back;
profile-only grids time the zoo models (INT8 too with --int8), and --no-latency skips it all."""

import json

import pytest

from ablate_helpers import FakeProfiler, FakeTrain, load_outputs, table_cells, write_grid
from gnv2.ablate.api import ablate
from gnv2.ablate.profiles import ProfileCache
from gnv2.ablate.state import read_row
from gnv2.export.bench import cpu_model

GRID = """name: lat
title: Two tiny rows
baseline: v8n
train: {epochs: 2, imgsz: 64}
rows:
  - {model: yolov8n, label: v8n}
  - {model: yolov5n, label: v5n}
"""
PNG = b"\x89PNG\r\n\x1a\n"


class CheckpointTrain(FakeTrain):
    """FakeTrain's files and numbers, with a real best.pt of the row's model: what the latency step exports."""

    def __call__(self, model, data, run_dir, resume=None, **settings):
        from gnv2.models import build_model
        from gnv2.models.io import save_weights

        run_dir = super().__call__(model, data, run_dir, resume=resume, **settings)
        save_weights(build_model(model, nc=2, names=["person", "cow"]), run_dir / "weights" / "best.pt")
        return run_dir


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from gnv2.datasets.synth import generate

    root = tmp_path_factory.mktemp("latency")
    data = generate(root / "data", n=4, imgsz=64, seed=0, val_fraction=0.5)
    grid = write_grid(root / "lat.yaml", GRID)
    run = lambda: ablate(grid, data=data, out=root / "out", train_fn=CheckpointTrain(), latency=True,  # noqa: E731
                         latency_rounds=3, profiles=ProfileCache(profiler=FakeProfiler()), log=lambda *_: None)
    return root / "out", run(), run


def pareto_by_hand(points, cost):
    """Labels not dominated (no other point as cheap or cheaper and as good or better, one strictly)."""
    return sorted(p["label"] for p in points if not any(
        q is not p and q[cost] <= p[cost] and q["mAP50-95"] >= p["mAP50-95"]
        and (q[cost], q["mAP50-95"]) != (p[cost], p["mAP50-95"]) for q in points))


def test_every_done_row_has_its_latency_in_report_csv_and_json(trained):
    out, result, _ = trained
    timed = json.loads((out / "latency.json").read_text())
    assert timed["setup"]["cpu"] == cpu_model() and timed["setup"]["rounds"] == 3 and timed["formats"] == ["onnx"]
    files = load_outputs(out)
    recs = files["json"]
    assert [r["status"] for r in recs] == ["done", "done"]
    cells = table_cells(files["md"], "lat")
    header = cells["__header__"]
    assert "CPU ms" in header and "CPU p90 ms" in header and "INT8 ms" not in header
    for rec, row in zip(recs, files["csv"]):
        t = timed["rows"][rec["run_id"]]
        best = out / read_row(out / rec["run_id"])["run_dir"] / "weights" / "best.pt"
        assert t["source"]["weights"] == str(best.resolve())  # the trained weights, not the zoo model
        assert t["imgsz"] == rec["imgsz"] == 64 and t["onnx"]["runs"] == 3
        assert 0 < t["onnx"]["median_ms"] <= t["onnx"]["p90_ms"]
        assert rec["latency_ms"] == t["onnx"]["median_ms"] and rec["latency_p90_ms"] == t["onnx"]["p90_ms"]
        assert float(row["latency_ms"]) == rec["latency_ms"] and float(row["latency_p90_ms"]) == rec["latency_p90_ms"]
        assert rec["int8_ms"] is None and row["int8_ms"] == ""
        shown = cells[rec["label"]]
        assert shown[header.index("CPU ms")].strip("*") == f"{rec['latency_ms']:.2f}"
        assert shown[header.index("CPU p90 ms")].strip("*") == f"{rec['latency_p90_ms']:.2f}"
    note = next(line for line in files["md"].splitlines() if line.startswith("Latency: "))
    assert f"CPU: {cpu_model()}." in note and "imgsz 64" in note and "3 interleaved rounds" in note


def test_tradeoff_png_plots_map_against_latency_and_gflops_with_the_pareto_front(trained):
    out, result, _ = trained
    png = (out / "tradeoff.png").read_bytes()
    assert png[:8] == PNG and len(png) > 10_000
    recs = result["records"]
    drawn = result["drawn"]["tradeoff"]
    assert set(drawn) == {"latency_ms", "gflops"}
    for cost, panel in drawn.items():
        assert panel["labels"] == [r["label"] for r in recs]
        assert panel["x"] == [r[cost] for r in recs] and panel["y"] == [r["mAP50-95"] for r in recs]
        points = [{"label": r["label"], cost: r[cost], "mAP50-95": r["mAP50-95"]} for r in recs]
        assert sorted(panel["front"]) == pareto_by_hand(points, cost)


def test_a_rerun_reads_the_timings_back(trained):
    out, _, run = trained
    before = (out / "latency.json").read_bytes()
    again = run()
    assert (out / "latency.json").read_bytes() == before
    assert [r["latency_ms"] for r in again["records"]] == [r["latency_ms"] for r in load_outputs(out)["json"]]


def test_profile_only_times_the_zoo_models_and_no_latency_skips_it(tmp_path):
    from gnv2.cli import main

    grid = write_grid(tmp_path / "one.yaml", "name: lat\ntrain: {imgsz: 64}\nrows: [yolov8n]\n")
    out = tmp_path / "p"
    cli = lambda *argv: main([str(a) for a in argv])  # noqa: E731
    assert cli("ablate", "--grid", grid, "--profile-only", "--out", out, "--no-latency") == 0
    assert not (out / "latency.json").exists() and not (out / "tradeoff.png").exists()
    header = table_cells((out / "report.md").read_text(), "lat")["__header__"]
    assert header == ["model", "params (M)", "Δ%", "GFLOPs", "Δ%", "size (MB)", "Δ%", "status"]
    assert cli("ablate", "--grid", grid, "--profile-only", "--out", out, "--int8", "--latency-rounds", 2) == 0
    timed = json.loads((out / "latency.json").read_text())
    assert {r: t["source"] for r, t in timed["rows"].items()} == {"lat-yolov8n-s0": {"model": "yolov8n", "nc": 2}}
    files = load_outputs(out)
    cells = table_cells(files["md"], "lat")
    for rec in files["json"]:
        t = timed["rows"][rec["run_id"]]
        assert rec["status"] == "profiled" and t["onnx-int8"]["runs"] == 2
        assert (rec["latency_ms"], rec["int8_ms"]) == (t["onnx"]["median_ms"], t["onnx-int8"]["median_ms"])
        assert cells[rec["label"]][cells["__header__"].index("INT8 ms")].strip("*") == f"{rec['int8_ms']:.2f}"
    assert "FP32 and INT8 (onnx-int8)" in files["md"]
    assert (out / "tradeoff.png").read_bytes()[:8] == PNG  # latency against GFLOPs: nothing was trained
