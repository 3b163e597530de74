"""`gnv2 prune` and `gnv2 train --teacher` on bad input: one error line, exit 2, inputs unchanged, no run folder."""

import torch
from harness import assert_one_error, assert_unchanged, run_gnv2, snapshot

from gnv2.models import build_model
from gnv2.models.io import save_weights


def test_prune_refuses_bad_input_in_one_line(tmp_path):
    torch.manual_seed(0)
    good = save_weights(build_model("yolov8n", names=["person", "cow"]), tmp_path / "good.pt")
    broken = tmp_path / "broken.pt"
    broken.write_bytes(good.read_bytes()[:5000])
    before = snapshot(good, broken)
    out = tmp_path / "runs"
    cases = [
        (["--weights", broken, "--epochs", "0"], ("broken.pt",)),
        (["--weights", good, "--data", tmp_path / "d.yaml", "--teacher", tmp_path / "nope.pt"],
         ("nope.pt", "not found")),
        (["--weights", good, "--gflops", "0", "--epochs", "0"], ("--gflops 0",)),
        (["--weights", tmp_path / "model.onnx", "--epochs", "0"], ("model.onnx", ".pt")),
    ]
    for argv, words in cases:
        assert_one_error(run_gnv2("prune", *argv, "--out", out), "prune", *words)
    result = run_gnv2("prune", "--weights", good, "--importance", "taylor", "--out", out)
    assert result.rc == 2 and "invalid choice: 'taylor'" in result.err and "Traceback" not in result.err
    assert_unchanged(before, good, broken)
    assert not out.exists()


def test_train_refuses_a_teacher_that_is_not_a_pt(tmp_path):
    from gnv2.datasets.synth import generate

    data = generate(tmp_path / "data", n=4, imgsz=64, seed=1, workers=1)
    for teacher in (tmp_path / "missing.pt", tmp_path / "t.onnx"):
        result = run_gnv2("train", "--data", data, "--teacher", teacher, "--epochs", "1", "--imgsz", "64",
                          "--workers", "0", "--out", tmp_path / "runs")
        assert_one_error(result, "train", f"--teacher {teacher}", "not a .pt file")
    assert not (tmp_path / "runs").exists()
