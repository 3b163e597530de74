"""Training: the YOLOv8 recipe (task-aligned loss, SGD/AdamW with warm-up, EMA), resumable and distributed.

``train(model, data, **overrides) -> run_dir`` is the whole API; ``gnv2 train`` is a thin layer on it.
"""

import os
import sys
from pathlib import Path

__all__ = ["train", "find_resume_checkpoint", "shorten_openmp_spin", "keep_freed_memory"]

M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4  # glibc mallopt parameters (malloc.h)


def shorten_openmp_spin():
    """Before torch loads (OpenMP reads it then), tell OpenMP to stop spinning early; a value the user set wins.

    Idle OpenMP threads that spin long after each parallel region take the cores from the dataloader
    workers, from other jobs and from NNPACK's pool (``conv_kernel: winograd``). Measured on a busy 2-core
    Xeon, yolov8n at 128 px with 2 workers and the default direct kernels, 3 runs of 3 epochs each: 1.6-8 s
    an epoch at 10000 against 12-76 s at libgomp's default 300000. It changes no result, only who waits."""
    if "torch" not in sys.modules:
        os.environ.setdefault("GOMP_SPINCOUNT", "10000")


def keep_freed_memory() -> bool:
    """Ask glibc's malloc to keep freed blocks for reuse rather than hand them back to the kernel.

    A CPU training step frees and re-allocates the same large activation and gradient buffers every
    step. By default each buffer above the mmap threshold (at most 32 MiB) is a fresh mmap whose pages
    the kernel faults in and zeroes again; served from the heap instead, they are reused as they are.
    Measured on one 2-core AVX-512 Xeon, yolov8s at batch 8, imgsz 320: 8-15% in a bare step loop, but
    within noise in benchmarks/train_step.py (2.733 s with it, 2.718 s in an earlier run without). The
    cost is that the process keeps its peak memory until it exits. False (and nothing changed) where the C library has no mallopt.
    """
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, 2**31 - 1))


def find_resume_checkpoint(resume, out="runs/train") -> Path:
    """The last.pt to continue: a given .pt, a run folder's weights/last.pt, or the newest under ``out``."""
    from gnv2.utils.errors import CheckpointError

    if resume is True or resume in ("", "True", "true"):
        candidates = sorted(Path(out).glob("*/weights/last.pt"), key=lambda p: p.stat().st_mtime)
        if not candidates:
            raise CheckpointError(f"--resume: no run with weights/last.pt under {out}")
        return candidates[-1]
    path = Path(resume)
    if path.is_dir():
        path = path / "weights" / "last.pt"
    if not path.is_file():
        raise CheckpointError(f"--resume: {path} not found")
    return path


def train(model="yolov8n", data=None, config=None, resume=None, **overrides) -> Path:
    """Train ``model`` (zoo name, model YAML, weights .pt or a DetectionModel) on ``data`` (data.yaml).

    A .pt of other classes than the data's is fine-tuned onto them: its architecture rebuilt for the data's
    classes, its tensors transferred as ``weights`` (``gnv2.train.transfer.start_model``).

    ``config`` is an optional train YAML; ``overrides`` are hyper-parameters of configs/train/default.yaml.
    ``resume`` (True, a run folder or a last.pt) continues a stopped run with its saved config; only
    ``device`` and ``workers`` may be changed then.
    """
    from gnv2.models.io import load_weights
    from gnv2.train.checkpoint import is_resumable
    from gnv2.train.config import RECORDS, given_keys, locate_recorded, resolve_config
    from gnv2.train.resume_check import check_resume_state
    from gnv2.train.trainer import Trainer
    from gnv2.utils.errors import CheckpointError, UserError

    keep_freed_memory()
    if resume:
        path = find_resume_checkpoint(resume, overrides.get("out") or "runs/train")
        built, ckpt = load_weights(path)  # the model its config builds, its 'model' checked against it
        if ckpt.get("finished"):
            raise CheckpointError(f"{path}: this run already finished ({ckpt.get('epoch')} epochs); nothing to resume "
                                  f"(to train on from its weights: --model {path})")
        if not is_resumable(ckpt):
            raise CheckpointError(f"{path}: holds weights but no training state to resume (optimizer, RNG, run "
                                  f"config); to train from its weights: --model {path}")
        check_resume_state(ckpt, path, built)
        saved = dict(ckpt["config"])
        located = locate_recorded(saved, path)  # its data as resolved at the start, else as typed from here
        model, data = saved.pop("model"), saved.pop("data")
        saved = {k: v for k, v in saved.items() if k not in RECORDS}
        keep = {k: v for k, v in overrides.items() if k in ("device", "workers") and v is not None}
        cfg = resolve_config(**dict(saved, **keep))
        return Trainer(model, data, cfg, resume_from=path, located=located).fit()
    if data is None:
        raise UserError("train: no data given (a data.yaml path)")
    cfg = resolve_config(config, **overrides)
    if cfg["weights"] and not Path(cfg["weights"]).is_file():  # before any run folder is made
        raise CheckpointError(f"--weights {cfg['weights']}: file not found (a gnv2 or YOLOv8-reference .pt)")
    if cfg["weights"]:
        load_weights(cfg["weights"])  # read and checked (tensors against its config) before any run folder is made
    return Trainer(model, data, cfg, given=given_keys(config, **overrides)).fit()
