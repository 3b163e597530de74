"""Files gnv2 writes get the mode the umask gives, as ``open()`` would create them (0644 under umask 022),
not mkstemp's 0600: a runs folder shared by a team stays readable by the colleagues the umask allows.

Weights, checkpoints, ONNX, results.csv / args.yaml, PNG figures and the ablation report all go through
the one atomic writer (gnv2.utils.fileio), so each kind is written here once and its mode read back.
"""

import os
import stat

import pytest

from gnv2.ablate.api import ablate
from gnv2.ablate.profiles import ProfileCache
from gnv2.eval.plots import plot_results_csv
from gnv2.export.exporter import export
from gnv2.models import build_model
from gnv2.models.io import save_weights, weights_dict
from gnv2.train.checkpoint import save_checkpoint
from gnv2.train.records import RunFolder
from gnv2.utils.fileio import atomic_write_bytes


def mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def with_umask(mask, write):
    old = os.umask(mask)
    try:
        return write()
    finally:
        os.umask(old)


def profiler(name, nc=2, imgsz=640):
    return {"model": name, "nc": nc, "imgsz": imgsz, "params": 3_000_000, "gflops": 8.7, "size_mb": 6.2, "layers": 1}


def write_every_kind(root):
    """One file of every kind gnv2 writes, through the code that writes it in a real run."""
    model = build_model("yolov8n", nc=2, names=["person", "cow"])
    files = [save_weights(model, root / "weights.pt"), save_checkpoint(weights_dict(model), root / "last.pt")]
    files.append(export(model, "onnx", imgsz=64, parity=False, out=root / "model.onnx", log=lambda *_: None))
    run = RunFolder(root / "run")
    run.write_args({"epochs": 1, "imgsz": 64})
    run.append({"epoch": 1, "train/box_loss": 1.5, "mAP50": 0.25, "fitness": 0.1})
    files += [run.dir / "args.yaml", run.csv, plot_results_csv(run.csv, root / "results.png")]
    grid = root / "grid.yaml"
    grid.write_text("train: {imgsz: 64}\nrows: [yolov8n]\n")
    result = ablate(grid, out=root / "grid", profile_only=True, profiles=ProfileCache(profiler=profiler),
                    log=lambda *_: None)
    files += [result["report"], root / "grid" / "results.csv", root / "grid" / "complexity.png"]
    return files


def test_weights_onnx_csv_png_and_report_get_0644_under_umask_022(tmp_path):
    files = with_umask(0o022, lambda: write_every_kind(tmp_path))
    assert {p.suffix for p in map(type(tmp_path), files)} >= {".pt", ".onnx", ".csv", ".yaml", ".png", ".md"}
    assert {str(p): oct(mode(p)) for p in files} == {str(p): oct(0o644) for p in files}
    assert not list(tmp_path.rglob("*.tmp"))  # no temp file left beside them


@pytest.mark.parametrize("mask", [0o002, 0o027, 0o077])
def test_the_mode_follows_the_umask_like_open_does(tmp_path, mask):
    ours, theirs = tmp_path / "ours.bin", tmp_path / "open.bin"
    with_umask(mask, lambda: (atomic_write_bytes(ours, b"x"), theirs.write_bytes(b"x")))
    assert mode(ours) == mode(theirs) == 0o666 & ~mask
