"""`gnv2 bench`: every (model, format) row with consistent latency statistics, as a table and JSON."""

import json

import pytest

from export_helpers import one_torch_thread_per_module, run_cli  # noqa: F401 (autouse fixture)
from gnv2.export.bench import format_table, round_orders, time_round_robin


def test_round_robin_excludes_warmup_and_times_every_runner():
    calls = {"a": 0, "b": 0}

    def runner(key):
        def run(x):
            calls[key] += 1
        return run

    times = time_round_robin({"a": runner("a"), "b": runner("b")}, {"a": None, "b": None}, runs=7, warmup=3)
    assert calls == {"a": 10, "b": 10}
    assert [len(t) for t in times.values()] == [7, 7]


def test_rounds_visit_the_runners_in_seeded_orders_of_their_own():
    keys = ["torch", "onnx", "openvino", "ref-openvino"]
    orders = round_orders(keys, 30)
    assert all(sorted(o) == sorted(keys) for o in orders)  # every runner once a round
    assert len({tuple(o) for o in orders}) > 1  # not one fixed order
    assert {o[o.index("onnx") - 1] for o in orders if o.index("onnx")} == {"torch", "openvino", "ref-openvino"}
    assert round_orders(keys, 30) == orders and round_orders(keys, 30, seed=1) != orders  # reproducible
    seen = []
    runners = {k: (lambda x, k=k: seen.append(k)) for k in keys}
    times = time_round_robin(runners, dict.fromkeys(keys), runs=30, warmup=0)
    assert seen == [k for o in orders for k in o] and list(times) == keys


def test_bench_cli_rows_table_and_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    code, stdout, err = run_cli(["bench", "--models", "yolov8n,yolov5n", "--imgsz", 64, "--formats",
                                 "torch,onnx-int8", "--runs", 5, "--warmup", 1, "--threads", 1, "--calib", 2,
                                 "--profile", "--json", out], capsys)
    assert code == 0, err
    rows = json.loads(out.read_text())
    assert [(r["model"], r["format"]) for r in rows] == [(m, f) for m in ("yolov8n", "yolov5n")
                                                         for f in ("torch", "onnx-int8")]
    for r in rows:
        assert r["runs"] == 5 and r["threads"] == 1 and r["imgsz"] == 64
        assert 0 < r["median_ms"] <= r["p90_ms"]
        assert r["achieved_gflops"] == pytest.approx(r["gflops"] / (r["median_ms"] / 1e3), rel=0.01)
    assert rows[0]["gflops"] > rows[2]["gflops"] > 0  # yolov8n has more GFLOPs than yolov5n
    onnx_rows = [r for r in rows if r["format"] != "torch"]
    assert all(r["op_profile"][0]["share"] >= r["op_profile"][-1]["share"] for r in onnx_rows)
    for r in onnx_rows:  # per stage: the same kernel time, split by the exported layer names
        stages = {p["stage"]: p["ms"] for p in r["stage_profile"]}
        assert {"backbone", "neck", "head"} <= set(stages) <= {"backbone", "neck", "head", "layout"}
        assert sum(stages.values()) == pytest.approx(sum(p["ms"] for p in r["op_profile"]), rel=1e-3, abs=0.01)
    assert format_table(rows) in stdout
    assert "yolov8n onnx-int8: QLinearConv" in stdout  # where the time goes, per op type
    assert "    by stage: " in stdout and " backbone " in stdout


def test_compared_rows_are_timed_back_to_back_and_paired_per_round():
    from gnv2.export.bench import comparison_group, format_summary

    keys = [(m, f, s) for s in (320, 640) for m in ("yolov8s", "gnv2") for f in ("onnx", "openvino:bf16")]
    keys += [("yolov8s", "ref-openvino:bf16", s) for s in (320, 640)]
    orders = round_orders(keys, 20, group=comparison_group)
    assert all(sorted(o) == sorted(keys) for o in orders)
    for o in orders:  # each (size, format) group's rows sit together, in orders of their own
        spans = {}
        for i, k in enumerate(o):
            spans.setdefault(comparison_group(k), []).append(i)
        assert all(ix == list(range(ix[0], ix[0] + len(ix))) for ix in spans.values())
    assert len({tuple(o) for o in orders}) > 1

    def row(model, fmt, rounds, source="gnv2"):
        return {"model": model, "format": fmt, "imgsz": 320, "source": source, "round_ms": rounds,
                "median_ms": sorted(rounds)[len(rounds) // 2]}

    # load that drifts 2x between rounds: the medians disagree (2.00), the rounds do not (1.00)
    ours = row("yolov8s", "openvino:bf16", [10, 10, 20, 20, 20])
    ref = row("yolov8s", "ref-openvino:bf16", [10, 10, 10, 20, 20], source="reference")
    gnv2 = row("gnv2", "openvino:bf16", [9, 9, 9, 18, 18])
    text = format_summary([ours, gnv2, ref])
    assert "gnv2 openvino:bf16 20.0 ms / reference ref-openvino:bf16 10.0 ms = 2.00 (per round: 1.00, IQR 1.00-1.00)" in text
    assert "best-format ratio gnv2 / yolov8s = 0.45 (per round: 0.90, IQR 0.90-0.90)" in text
    assert "per round" not in format_summary([dict(ours, round_ms=None), dict(ref, round_ms=None)])
