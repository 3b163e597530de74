"""`torchrun --nproc_per_node 2 -m gnv2 train` on CPU (gloo): one epoch, one run folder written by rank 0."""

import csv
import os
import signal
import subprocess
import sys

from gnv2.models.io import read_checkpoint


def test_torchrun_two_cpu_ranks_write_one_run_folder(tiny_data, tmp_path):
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "gnv2", "train", "--data", str(tiny_data), "--model", "yolov8n", "--epochs", "1",
           "--imgsz", "64", "--batch", "8", "--nbs", "8", "--workers", "0", "--warmup-epochs", "0",
           "--close-mosaic", "0", "--no-plots", "--device", "cpu", "--out", str(tmp_path), "--name", "ddp"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:  # a hung rendezvous: take torchrun and both ranks down with it
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, stdout[-2000:] + stderr[-4000:]
    assert [p.name for p in tmp_path.iterdir()] == ["ddp"]
    run = tmp_path / "ddp"
    with open(run / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1 and float(rows[0]["train/total_loss"]) > 0
    ck = read_checkpoint(run / "weights" / "last.pt")
    assert ck["epoch"] == 1 and ck["config"]["batch"] == 8
    assert not any(k.startswith("module.") for k in ck["model"])  # saved unwrapped, loadable without DDP
    # 32 train images, 2 ranks x 4 images per step -> 4 batches per rank (the sampler split the data)
    assert "4/4" in stderr and "8/8" not in stderr
