"""The same command twice gives the same bits, and a resumed run (from any folder) ends as an uninterrupted one.

Every run here is one command: yolov8n on a dozen synthetic 64 px images, 2 epochs, the default conv kernels
(direct). Weights are compared with torch.equal on every tensor of last.pt's raw model and EMA in float32
(the in-process runs keep last.pt unstripped: the fp16 copy a finished run leaves could hide a difference in
the last bits), results.csv on every column but the wall times. CPU kernels split their sums by thread
count, so every run here uses one thread, as the child processes do (OMP_NUM_THREADS=1).
"""

import csv
import os
import shutil
import signal
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch
import yaml

from gnv2.datasets.synth import generate
from gnv2.models.io import read_checkpoint
from gnv2.train import checkpoint as ckpt_io
from gnv2.train import train
from gnv2.train import trainer as trainer_module
from gnv2.train.config import resolve_config
from gnv2.train.train_kernels import winograd_available
from hostile.harness import assert_one_error, run_gnv2
from test_train_resume import gnv2_train, results, wait_for_mid_epoch_checkpoint

DATA = "d/data.yaml"  # typed relative to the folder each run starts in
RUN = dict(epochs=2, imgsz=64, batch=4, nbs=4, workers=0, cache="none", warmup_epochs=0, close_mosaic=0,
           plots=False, save_period_iters=1, out="runs")  # conv_kernel left at its default (direct)


def flags(settings: dict) -> list:
    """``train(**settings)`` as gnv2 train flags."""
    out = []
    for key, value in settings.items():
        flag = "--" + key.replace("_", "-")
        out += ([flag] if value else ["--no-" + flag[2:]]) if isinstance(value, bool) else [flag, str(value)]
    return out


@contextmanager
def one_thread_in(folder, keep_last_unstripped=True):
    """Run in ``folder`` with one torch thread (as the child processes); last.pt left in float32 with its
    training state, so that the raw model and the EMA compare to the bit."""
    threads, cwd = torch.get_num_threads(), os.getcwd()
    with pytest.MonkeyPatch.context() as mp:
        if keep_last_unstripped:
            mp.setattr(ckpt_io, "strip_checkpoint", lambda path: path)
        torch.set_num_threads(1)
        os.chdir(folder)
        try:
            yield
        finally:
            os.chdir(cwd)
            torch.set_num_threads(threads)


def train_in(folder, name, **changes) -> Path:
    with one_thread_in(folder):
        return Path(folder) / train("yolov8n", DATA, name=name, **dict(RUN, **changes))


def assert_same_bits(run_a: Path, run_b: Path, keys=("model", "train_model")):
    a, b = (read_checkpoint(run / "weights" / "last.pt") for run in (run_a, run_b))
    assert a["epoch"] == b["epoch"] == RUN["epochs"]
    for key in keys:
        assert a[key].keys() == b[key].keys() and len(a[key]) > 100
        different = [k for k in a[key] if not torch.equal(a[key][k], b[key][k])]
        assert different == [], f"{key}: {len(different)} tensors differ, first {different[:3]}"
    rows = results(run_a)
    assert [int(r["epoch"]) for r in rows] == [1, 2] and rows == results(run_b)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """The folder the runs start in: d/ holds 20 synthetic images (16 train, 4 val)."""
    folder = tmp_path_factory.mktemp("repro")
    generate(folder / "d", n=20, imgsz=64, seed=1)
    return folder


@pytest.fixture(scope="module")
def straight(base):
    return train_in(base, "straight")


@pytest.fixture(scope="module")
def killed(base):
    """The same command as a child process, SIGKILLed inside epoch 2 (test_train_resume's way)."""
    with one_thread_in(base, keep_last_unstripped=False):  # the child inherits the folder
        proc = gnv2_train("--model", "yolov8n", "--data", DATA, "--name", "killed", *flags(RUN), pause_mid_epoch=True)
    run = base / "runs" / "killed"
    try:
        wait_for_mid_epoch_checkpoint(proc, run / "weights" / "last.pt")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    return run


def copy_of(run: Path, name: str) -> Path:
    return Path(shutil.copytree(run, run.parent / name))


def test_the_same_command_twice_gives_the_same_bits(base, straight):
    assert_same_bits(straight, train_in(base, "again"))


def test_workers_and_the_ram_image_cache_change_no_bit(base, straight):
    """Each item's augmentation is seeded by (seed, epoch, index), so 2 workers give what 0 do; a cached image
    is the decoded one, so whatever ``cache: auto`` decides from free memory, the bits stay."""
    assert_same_bits(straight, train_in(base, "workers2", workers=2, cache="ram"))


def test_a_run_resumed_from_another_folder_ends_bit_for_bit_as_the_uninterrupted_one(base, straight, killed,
                                                                                        tmp_path):
    run = copy_of(killed, "resumed_here")
    with one_thread_in(tmp_path):  # neither d/data.yaml nor runs/ is here: the resolved data path is used
        train(resume=str(run / "weights" / "last.pt"))
    assert_same_bits(straight, run)
    args = yaml.safe_load((run / "args.yaml").read_text())
    assert args["data"] == DATA and args["resolved"]["data"] == str((base / DATA).resolve())
    assert args["conv_kernel"] == "direct" and args["threads"] == 1


def test_gnv2_train_resume_with_an_absolute_last_pt_from_another_folder(base, straight, killed, tmp_path):
    run = copy_of(killed, "resumed_cli")
    result = run_gnv2("train", "--resume", run / "weights" / "last.pt", cwd=tmp_path)
    assert result.rc == 0, result.err[-3000:]
    reference = tmp_path / "straight_last.pt"  # the uninterrupted run's last.pt, stripped as the CLI's is
    shutil.copyfile(straight / "weights" / "last.pt", reference)
    ckpt_io.strip_checkpoint(reference)
    a, b = read_checkpoint(reference), read_checkpoint(run / "weights" / "last.pt")
    assert b["finished"] and a["model"].keys() == b["model"].keys()
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert results(run) == results(straight)


def test_resume_names_both_paths_when_the_data_is_under_neither(killed, tmp_path):
    ck = read_checkpoint(killed / "weights" / "last.pt")
    gone = tmp_path / "gone" / "data.yaml"
    ck["config"].update(data="gone/data.yaml", resolved=dict(ck["config"]["resolved"], data=str(gone)))
    last = ckpt_io.save_checkpoint(ck, tmp_path / "run" / "weights" / "last.pt")
    (tmp_path / "elsewhere").mkdir()
    result = run_gnv2("train", "--resume", last, cwd=tmp_path / "elsewhere")
    assert_one_error(result, "train", f"{gone} (recorded)", "gone/data.yaml (as typed", str(tmp_path / "elsewhere"))


class KernelsApplied(Exception):
    pass


def test_resume_applies_the_recorded_conv_kernel(killed, tmp_path, monkeypatch):
    name = "winograd" if winograd_available() else "row-depthwise"  # not the default: the record must win
    ck = read_checkpoint(killed / "weights" / "last.pt")
    ck["config"]["conv_kernel"] = name
    last = ckpt_io.save_checkpoint(ck, tmp_path / "run" / "weights" / "last.pt")
    applied = []

    def spy(model, kernels):
        applied.append(kernels)
        raise KernelsApplied  # the choice is all this test needs; no training

    monkeypatch.setattr(trainer_module, "apply_kernels", spy)
    with one_thread_in(tmp_path, keep_last_unstripped=False), pytest.raises(KernelsApplied):
        train(resume=str(last), conv_kernel="direct")  # only device and workers may change on resume
    assert applied == [name]


def test_the_default_is_direct_and_nothing_is_timed_at_start_up(base, tmp_path, monkeypatch):
    """A kernel check would have to run training steps: no backward pass, no perf_counter before the loop."""
    def refuse(*_, **__):
        raise AssertionError("a training step or a timing ran at start-up")

    cfg = resolve_config(out=str(tmp_path))  # the defaults as they are
    assert cfg["conv_kernel"] == "direct"
    trainer = trainer_module.Trainer("yolov8n", base / DATA, cfg)
    for target, attr in ((torch.autograd, "backward"), (torch.Tensor, "backward"), (trainer_module.time,
                                                                                    "perf_counter")):
        monkeypatch.setattr(target, attr, refuse)
    with one_thread_in(tmp_path, keep_last_unstripped=False):
        trainer.before_train()
    assert trainer.cfg["conv_kernel"] == "direct"
    assert all(type(m) is torch.nn.Conv2d for m in trainer.model.modules() if isinstance(m, torch.nn.Conv2d))
    assert yaml.safe_load((trainer.run.dir / "args.yaml").read_text())["conv_kernel"] == "direct"


def test_a_resume_with_another_thread_count_says_so(capsys):
    trainer_module.note_thread_change(torch.get_num_threads())
    assert capsys.readouterr().out == ""
    trainer_module.note_thread_change(torch.get_num_threads() + 3)
    out = capsys.readouterr().out
    assert f"trained with {torch.get_num_threads() + 3} CPU threads" in out and out.count("\n") == 1
