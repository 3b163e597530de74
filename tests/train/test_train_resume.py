"""A training process killed with SIGKILL mid-epoch resumes with --resume and ends where an uninterrupted run
of the same command ends: the same per-epoch losses and metrics, the same weights, to the bit."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from gnv2.models.io import read_checkpoint
from gnv2.utils.errors import CheckpointError

EPOCHS = 3


# `gnv2 train` as the CLI runs it, except that right after writing a last.pt inside epoch 2 (iteration >= 2) it
# leaves a `paused` file beside the run's weights folder and sleeps until it is killed: the kill then lands
# mid-epoch however fast the machine trains (polling last.pt raced a run that finished before it was caught).
PAUSING_TRAIN = """
import sys, time
from pathlib import Path
from gnv2.cli import main
from gnv2.train import checkpoint
real_save = checkpoint.save_checkpoint
def save_then_pause(ckpt, path):
    out = real_save(ckpt, path)
    if Path(path).name == "last.pt" and ckpt.get("epoch") == 1 and ckpt.get("iteration", 0) >= 2:
        (Path(path).parent.parent / "paused").write_text(str(ckpt["iteration"]))
        time.sleep(3600)
    return out
checkpoint.save_checkpoint = save_then_pause
sys.argv[0] = "gnv2"
sys.exit(main())
"""


def gnv2_train(*args, log=subprocess.PIPE, pause_mid_epoch=False):
    """``python -m gnv2 train ARGS``; with ``pause_mid_epoch`` the child stops after a mid-epoch checkpoint."""
    cmd = [sys.executable, *(("-c", PAUSING_TRAIN) if pause_mid_epoch else ("-m", "gnv2")), "train", *args]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, text=True)


def wait_for_mid_epoch_checkpoint(proc, last, timeout=240):
    """Wait until a ``pause_mid_epoch`` child sits after its checkpoint inside epoch 2; that checkpoint."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"training ended before it could be killed:\n{proc.stdout.read()[-3000:]}")
        if (last.parent.parent / "paused").is_file():
            ck = read_checkpoint(last)
            assert ck["epoch"] == 1 and ck["iteration"] >= 2
            return ck
        time.sleep(0.05)
    pytest.fail("no mid-epoch checkpoint appeared")


def every_checkpoint_loads(weights: Path):
    files = sorted(weights.iterdir())
    for f in files:
        if f.suffix == ".pt":
            read_checkpoint(f)  # raises CheckpointError on a half-written file
    return files


def results(run):
    """results.csv rows without the columns that may differ between two runs (wall times, `time` their sum)."""
    with open(run / "results.csv") as f:
        return [{k: v for k, v in r.items() if k not in ("time", "epoch_time_s", "val_time_s")}
                for r in csv.DictReader(f)]


def test_sigkill_mid_epoch_then_resume_ends_like_an_uninterrupted_run(tiny_data, tmp_path):
    args = ["--data", str(tiny_data), "--model", "yolov8n", "--epochs", str(EPOCHS), "--imgsz", "64",
            "--batch", "4", "--workers", "0", "--warmup-epochs", "0", "--close-mosaic", "1", "--no-plots",
            "--save-period-iters", "1", "--conv-kernel", "direct", "--out", str(tmp_path)]
    straight_log = open(tmp_path / "straight.log", "w")
    straight = gnv2_train(*args, "--name", "straight", log=straight_log)  # the same command, never interrupted
    proc = gnv2_train(*args, "--name", "run", pause_mid_epoch=True)
    run = tmp_path / "run"
    try:
        wait_for_mid_epoch_checkpoint(proc, run / "weights" / "last.pt")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    every_checkpoint_loads(run / "weights")
    with open(run / "results.csv") as f:
        assert [r["epoch"] for r in csv.DictReader(f)] in (["1"], ["1", "2"])

    resumed = gnv2_train("--resume", str(run), "--workers", "0")
    try:
        out, _ = resumed.communicate(timeout=300)
    finally:
        if resumed.poll() is None:
            resumed.kill()
            resumed.wait()
    assert resumed.returncode == 0, out[-3000:]
    files = every_checkpoint_loads(run / "weights")
    assert [f.name for f in files] == ["best.pt", "last.pt"]  # no temp files left behind
    final = read_checkpoint(run / "weights" / "last.pt")
    assert final["epoch"] == EPOCHS and final["finished"]
    rows = results(run)
    assert [int(r["epoch"]) for r in rows] == list(range(1, EPOCHS + 1))
    straight.wait(timeout=300)
    straight_log.close()
    assert straight.returncode == 0, (tmp_path / "straight.log").read_text()[-3000:]
    assert rows == results(tmp_path / "straight")  # losses, learning rates, P, R, mAP of every epoch
    for name in ("last.pt", "best.pt"):
        a, b = (read_checkpoint(d / "weights" / name) for d in (run, tmp_path / "straight"))
        assert a["epoch"] == b["epoch"] == EPOCHS and a["model"].keys() == b["model"].keys()
        assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    with pytest.raises(CheckpointError, match="already finished"):
        from gnv2.train import train

        train(resume=run)
