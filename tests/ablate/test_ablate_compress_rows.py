"""Grid rows that compress: ``teacher:`` (a .pt or another row, trained first) and ``prune:`` (gnv2 prune of
the row's trained weights, fine-tuned distilled). Parsing refuses mistakes naming the row; the plan puts
what a run needs first and shares the unpruned training; a real tiny grid lands a distilled and a pruned
row in the report with their measured latency and the pruned model's own params and GFLOPs."""

import json

import pytest
import yaml

from ablate_helpers import load_outputs, table_cells, write_grid
from gnv2.ablate.grid import load_grid
from gnv2.ablate.plan import expand
from gnv2.ablate.state import read_row
from gnv2.utils.errors import ConfigError

TRAIN = "{epochs: 1, imgsz: 64, batch: 8, workers: 0, plots: false}"


@pytest.mark.parametrize("rows, message", [
    ("[{model: yolov8n, label: a, teacher: b}]", "teacher 'b' is not another row of the table"),
    ("[{model: yolov8n, label: a, teacher: a}]", "teacher 'a' is not another row"),
    ("[{model: yolov8n, label: a, teacher: b}, {model: yolov8s, label: b, teacher: a}]", "form a cycle"),
    ("[{model: yolov8n, label: a, teacher: gone.pt}]", "teacher gone.pt: file not found"),
    ("[{model: yolov8n, label: a, prune: {gflops: 0.6, ratio: 2}}]", "prune: unknown key 'ratio'"),
    ("[{model: yolov8n, label: a, prune: {steps: 2}}]", "gflops (a ratio of the model's GFLOPs between 0 and 1)"),
    ("[{model: yolov8n, label: a, prune: {gflops: 1.5}}]", "between 0 and 1"),
    ("[{model: yolov8n, label: a, prune: {gflops: 0.6, epochs: 0}}]", "scored after its fine-tune"),
    ("[{model: yolov8n, label: a, prune: {gflops: yes}}]", "gflops must be a number"),
    ("[{model: yolov8n, label: a, prune: 0.6}]", "'prune' must be a mapping"),
    ("[{model: yolov8n, label: b}, {model: yolov8n, label: a, teacher: b, overrides: {teacher: x.pt}}]",
     "give the teacher once"),
])
def test_teacher_and_prune_mistakes_name_the_row_and_line(tmp_path, rows, message):
    grid = write_grid(tmp_path / "g.yaml", f"name: t\nrows:\n  {rows}\n")
    with pytest.raises(ConfigError) as e:
        load_grid(grid)
    assert message in str(e.value) and str(grid) in str(e.value) and "table 't'" in str(e.value)


def test_plan_trains_teachers_first_shares_the_unpruned_run_and_pairs_seeds(tmp_path):
    grid = write_grid(tmp_path / "g.yaml", """name: t
rows:
  - {model: gnv2, label: gnv2-p, teacher: big, prune: {gflops: 0.6}}
  - {model: gnv2, label: gnv2-kd, teacher: big}
  - {model: yolov8n, label: n-p, prune: {gflops: 0.5, steps: 1}}
  - {model: yolov8s, label: big}
""")
    runs, layout = expand(load_grid(grid), seeds=2)
    order = [r.run_id for r in runs]
    assert order == ["t-big-s0", "t-big-s1", "t-gnv2-kd-s0", "t-gnv2-kd-s1", "t-gnv2-p-s0", "t-gnv2-p-s1",
                     "t-n-p-s0-unpruned", "t-n-p-s0", "t-n-p-s1-unpruned", "t-n-p-s1"]
    by_id = {r.run_id: r for r in runs}
    for s in (0, 1):
        kd, pruned = by_id[f"t-gnv2-kd-s{s}"], by_id[f"t-gnv2-p-s{s}"]
        assert kd.teacher is by_id[f"t-big-s{s}"] and kd.seed == s
        assert pruned.parent is kd and pruned.teacher is by_id[f"t-big-s{s}"]  # gnv2-kd's training is shared
        assert pruned.recipe() == {"teacher": f"t-big-s{s}", "prune": {"gflops": 0.6}, "parent": f"t-gnv2-kd-s{s}"}
        lone = by_id[f"t-n-p-s{s}"]
        assert lone.parent.run_id == f"t-n-p-s{s}-unpruned" and lone.parent.members == [] and lone.parent.teacher is None
    rows = {row.label: ids for row, ids in layout[0][1]}
    assert rows["n-p"] == ["t-n-p-s0", "t-n-p-s1"] and "t-n-p-s0-unpruned" not in sum(rows.values(), [])
    assert [row.label for row, _ in layout[0][1]] == ["gnv2-p", "gnv2-kd", "n-p", "big"]  # the grid's order


def test_a_row_distilled_from_a_row_and_a_pruned_row_land_in_the_report_with_latency(tmp_path):
    from gnv2.ablate.api import ablate
    from gnv2.datasets.synth import generate
    from gnv2.models.io import load_weights
    from gnv2.models.profile import count_gflops

    data = generate(tmp_path / "data", n=8, imgsz=64, seed=0, val_fraction=0.25)
    grid = write_grid(tmp_path / "c.yaml", f"""name: c
baseline: big
train: {TRAIN}
rows:
  - {{model: yolov8n, label: big}}
  - {{model: yolov8n, label: kd, teacher: big}}
  - {{model: yolov8n, label: kd-p, teacher: big, prune: {{gflops: 0.7, steps: 1, epochs: 1}}}}
""")
    out = tmp_path / "out"
    result = ablate(grid, data=data, out=out, latency=True, latency_rounds=2, log=lambda *_: None)
    assert result["outcomes"] == {"c-big-s0": "done", "c-kd-s0": "done", "c-kd-p-s0": "done"}
    big, kd, kdp = (read_row(out / f"c-{label}-s0") for label in ("big", "kd", "kd-p"))
    teacher_pt = (out / big["run_dir"] / "weights" / "best.pt").resolve()
    assert yaml.safe_load((out / kd["run_dir"] / "args.yaml").read_text())["teacher"] == str(teacher_pt)
    record = json.loads((out / "c-kd-p-s0" / "prune" / "prune.json").read_text())
    assert record["weights"] == str((out / kd["run_dir"] / "weights" / "best.pt").resolve())  # the shared training
    assert record["teacher"] == str(teacher_pt)
    pruned, _ = load_weights(out / kdp["weights"])
    assert kdp["profile"]["gflops"] == round(count_gflops(pruned, 64), 4) < 0.75 * kd["profile"]["gflops"]
    last_finetune = json.loads((out / "c-kd-p-s0" / "prune" / "finetune1" / "metrics.json").read_text())
    assert kdp["metrics"]["mAP50"] == last_finetune["mAP50"]
    timed = json.loads((out / "latency.json").read_text())["rows"]
    assert timed["c-kd-p-s0"]["source"]["weights"] == str((out / kdp["weights"]).resolve())
    files = load_outputs(out)
    rec = {r["label"]: r for r in files["json"]}
    assert rec["kd-p"]["latency_ms"] == timed["c-kd-p-s0"]["onnx"]["median_ms"] > 0
    assert (rec["kd"]["teacher"], rec["kd-p"]["teacher"], rec["kd-p"]["prune_gflops"]) == ("big", "big", 0.7)
    cells = table_cells(files["md"], "c")
    header = cells["__header__"]
    assert cells["kd-p"][header.index("CPU ms")].strip("*") == f"{rec['kd-p']['latency_ms']:.2f}"
    assert result["drawn"]["tradeoff"]["latency_ms"]["labels"] == ["big", "kd", "kd-p"]
    again = ablate(grid, data=data, out=out, latency=True, latency_rounds=2, log=lambda *_: None)
    assert set(again["outcomes"].values()) == {"skipped"}
