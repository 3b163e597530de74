"""A pruned .pt is an ordinary gnv2 .pt: load_model, `gnv2 profile`, ONNX export with its parity check take it;
`gnv2 prune` fine-tunes each step from the unpruned parent as teacher and measures latency after pruning."""

import json

import pytest
import torch

from gnv2.cli import main
from gnv2.datasets.synth import NAMES, generate
from gnv2.export.exporter import export
from gnv2.models import build_model
from gnv2.models.io import save_weights
from gnv2.models.profile import count_gflops
from gnv2.prune import prune
from gnv2.runtime.loader import load_model

FAST_TRAIN = dict(batch=4, nbs=4, workers=0, warmup_epochs=0, close_mosaic=0, plots=False)


@pytest.fixture(scope="module")
def parent(tmp_path_factory):
    torch.manual_seed(3)
    folder = tmp_path_factory.mktemp("parent")
    model = build_model("yolov8n", names=list(NAMES))
    return save_weights(model, folder / "parent.pt", extra={"config": {"imgsz": 64}})


@pytest.fixture(scope="module")
def pruned(parent, tmp_path_factory):
    out = tmp_path_factory.mktemp("prune_runs")
    code = main(["prune", "--weights", str(parent), "--gflops", "0.7", "--steps", "1", "--epochs", "0",
                 "--no-latency", "--out", str(out), "--name", "p"])
    assert code == 0
    return out / "p"


def test_prune_writes_a_smaller_ordinary_pt(parent, pruned):
    record = json.loads((pruned / "prune.json").read_text())
    assert record["after"]["gflops"] <= 0.7 * record["before"]["gflops"] + 1e-9
    assert record["after"]["params"] < record["before"]["params"] and record["importance"] == "l2"
    loaded = load_model(pruned / "pruned.pt")
    assert loaded.imgsz == 64 and loaded.model.yaml["widths"]
    assert abs(count_gflops(loaded.model, 640) - record["after"]["gflops"]) < 1e-3
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        assert loaded.model(x).shape == load_model(parent).model(x).shape


def test_profile_takes_the_pruned_pt(pruned, capsys):
    assert main(["profile", str(pruned / "pruned.pt"), "--json", "--nc", "2"]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    record = json.loads((pruned / "prune.json").read_text())
    assert row["gflops"] == pytest.approx(record["after"]["gflops"], abs=1e-3)
    assert row["params"] == record["after"]["params"]


def test_the_pruned_pt_exports_to_onnx_and_passes_parity(pruned, tmp_path):
    path = export(str(pruned / "pruned.pt"), "onnx", imgsz=64, out=tmp_path / "pruned.onnx", progress=False,
                  log=lambda *a: None)  # a parity failure raises ParityError and removes the file
    assert path.is_file() and path.stat().st_size > 10_000


@pytest.mark.slow
def test_prune_fine_tunes_from_the_parent_and_times_both(parent, tmp_path):
    data = generate(tmp_path / "data", n=8, imgsz=64, seed=2, workers=1)
    folder = prune(parent, data, gflops=0.6, steps=2, epochs=1, out=tmp_path / "runs", name="ft", log=lambda *a: None,
                   **FAST_TRAIN)
    record = json.loads((folder / "prune.json").read_text())
    assert [s["step"] for s in record["steps"]] == [1, 2] and record["teacher"] == str(parent)
    assert record["after"]["gflops"] <= 0.6 * record["before"]["gflops"] + 1e-9
    for k in (1, 2):  # each step an ordinary run, distilled from the parent (its distill.csv)
        assert (folder / f"finetune{k}" / "distill.csv").is_file()
    timing = record["latency"]
    assert set(timing) == {str(parent), str(folder / "pruned.pt")}
    assert all(t["onnx"]["median_ms"] > 0 for t in timing.values())


def test_bad_prune_arguments_are_one_line(parent, tmp_path, capsys):
    assert main(["prune", "--weights", str(parent), "--gflops", "1.5", "--out", str(tmp_path)]) == 2
    assert main(["prune", "--weights", str(parent), "--out", str(tmp_path)]) == 2  # fine-tune needs --data
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "--gflops 1.5" in err[0] and "--data is required" in err[1]


@pytest.mark.slow
def test_prune_under_torchrun_prunes_on_rank_0_and_fine_tunes_on_both(parent, tmp_path):
    """Two CPU ranks (gloo): one folder, rank 0's steps, each fine-tune one DDP run, one report line."""
    import os
    import subprocess
    import sys

    data = generate(tmp_path / "data", n=8, imgsz=64, seed=1, workers=1)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", "-m", "gnv2",
           "prune", "--weights", str(parent), "--data", str(data), "--gflops", "0.7", "--steps", "2", "--epochs", "1",
           "--batch", "4", "--workers", "0", "--device", "cpu", "--no-latency", "--out", str(tmp_path / "runs"),
           "--name", "ddp"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["ddp"]  # both ranks wrote into rank 0's folder
    record = json.loads((tmp_path / "runs" / "ddp" / "prune.json").read_text())
    assert record["world_size"] == 2 and [s["step"] for s in record["steps"]] == [1, 2]
    for step in record["steps"]:
        assert json.loads((tmp_path / "runs" / "ddp" / f"finetune{step['step']}" / "metrics.json").read_text())["epochs_done"] == 1
    assert record["after"]["gflops"] <= 0.7 * record["before"]["gflops"] + 1e-9
    assert proc.stdout.count("pruned: ") == 1 and proc.stdout.count("prune step 2/2") == 1
