"""``gnv2 prune``: iterative structured pruning to a GFLOPs ratio, each step followed by a short fine-tune.

    parent .pt --(prune to g^(1/steps) of the GFLOPs)--> step1.pt --(fine-tune, parent as teacher)--> ...

Each fine-tune is an ordinary ``gnv2 train`` run of the step's ``.pt`` (so its optimizer and EMA are built
anew for the pruned widths), distilled from the unpruned parent unless ``teacher`` says otherwise. The
GFLOPs inside the loop are counted, never timed; the latency of the parent and the result is measured once
at the end, interleaved in one process (gnv2.export.bench.onnx_latency). Under torchrun rank 0 alone picks
the folder, prunes and writes each step's .pt (the others wait at a barrier), every rank fine-tunes it as one
DDP ``gnv2 train``, and rank 0 alone writes prune.json and times the result.
"""

import inspect
import json
import shutil
import time
from pathlib import Path

import torch

from gnv2.models.io import load_weights, save_weights
from gnv2.models.profile import count_gflops, count_params
from gnv2.models.widths import changed_widths
from gnv2.models.zoo import model_from_config
from gnv2.prune.graph import DEFAULT_IMPORTANCE, IMPORTANCES, KEPT_WHOLE, prune_to
from gnv2.utils.errors import ConfigError
from gnv2.utils.fileio import atomic_write_text, next_run_dir

COUNT_SIZE = 128  # the loop's GFLOPs are counted at this size (cheap; the ratio is the same at 640)


def unpruned_twin(model):
    """The model its definition builds without ``widths``: what ``changed_widths`` compares against."""
    cfg = {k: v for k, v in model.yaml.items() if k != "widths"}
    return model_from_config(cfg, names=model.names, model_name=model.model_name)


def prune_model(model, ratio, importance=DEFAULT_IMPORTANCE, source="model", count_size=COUNT_SIZE):
    """Prune ``model`` (in place) to ``ratio`` of its GFLOPs; its ``yaml`` then records the new widths.

    Returns the ratio reached. A module Torch-Pruning cannot trace is one ConfigError naming it."""
    if importance not in IMPORTANCES:
        raise ConfigError(f"--importance {importance!r}: choose from {', '.join(IMPORTANCES)}")
    refuse_untraceable(model, source)
    start = count_gflops(model, count_size)
    example = torch.zeros(1, 3, count_size, count_size)
    shapes = output_shapes(model, example)
    try:
        reached = prune_to(model, start * ratio, lambda m: count_gflops(m, count_size), importance, count_size)
        same = output_shapes(model, example) == shapes  # a forward that breaks names its module below
    except (RuntimeError, IndexError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise ConfigError(f"{source}: cannot prune {model.model_name}: {where_it_failed(e)}") from None
    if not same:
        raise ConfigError(f"{source}: pruning {model.model_name} changed its head's output shapes; not supported")
    if reached >= start * 0.999:
        kept = sorted({type(m).__name__ for m in model.modules() if type(m).__name__ in KEPT_WHOLE})
        raise ConfigError(f"{source}: nothing of {model.model_name} could be pruned (kept whole: "
                          f"{', '.join(kept) or 'the head outputs'}); no group of channels is free to remove")
    model.yaml = dict(model.yaml, widths=changed_widths(model, unpruned_twin(model)))
    return reached / start


# modules around which Torch-Pruning 1.6's group search (DependencyGraph.get_all_groups) did not finish in
# 6-9 minutes on yolov8s-ghostnetv2-eca / -mhsa at 64 px: refused up front rather than left to hang
UNTRACEABLE = {"ECA": "its 1-D convolution across the pooled channels", "MHSA": "its attention over flattened maps"}


def refuse_untraceable(model, source):
    """One ConfigError naming the first module (class, file:line) whose dependency graph does not resolve."""
    for m in model.modules():
        why = UNTRACEABLE.get(type(m).__name__)
        if why:
            cls = type(m)
            where = f"{Path(inspect.getsourcefile(cls)).name}:{inspect.getsourcelines(cls)[1]}"
            raise ConfigError(f"{source}: cannot prune {model.model_name}: {cls.__name__} ({where}): {why} makes "
                              f"Torch-Pruning's group search run without end; prune a model without {cls.__name__}")


def output_shapes(model, x):
    """The raw head output's shapes in train mode (both YOLOv10 branches), without a gradient."""
    model.train()
    with torch.no_grad():
        out = model(x)
    maps = [*out["one2many"], *out["one2one"]] if isinstance(out, dict) else out
    return [tuple(t.shape) for t in maps]


def where_it_failed(error):
    """The gnv2 module whose code raised ``error`` (the innermost frame under gnv2/models), with the error."""
    import traceback

    frames = [f for f in traceback.extract_tb(error.__traceback__) if "/gnv2/models/" in f.filename]
    at = f" in {Path(frames[-1].filename).stem}.py:{frames[-1].lineno} ({frames[-1].name})" if frames else ""
    return f"{type(error).__name__}{at}: {' '.join(str(error).split())[:200]}"


def prune(weights, data=None, gflops=0.6, steps=2, epochs=1, importance=DEFAULT_IMPORTANCE, teacher="parent",
          out="runs/prune", name="exp", latency=True, log=print, **train_overrides) -> Path:
    """Prune ``weights`` (a gnv2 .pt) to ``gflops`` x its GFLOPs in ``steps`` steps, fine-tuning ``epochs`` on
    ``data`` after each (0: no fine-tune, no data needed). ``teacher``: "parent" (default), a .pt, or None.

    Writes OUT/NAME/pruned.pt and prune.json (params, GFLOPs at 640, steps, latency); returns the folder."""
    if not 0 < float(gflops) < 1:
        raise ConfigError(f"--gflops {gflops}: a ratio of the model's GFLOPs between 0 and 1 (0.6 keeps 60%)")
    if int(steps) < 1:
        raise ConfigError(f"--steps {steps}: at least 1")
    if int(epochs) > 0 and not data:
        raise ConfigError("--data is required to fine-tune after each step (or --epochs 0 to prune only)")
    parent_path = Path(weights)
    if parent_path.suffix.lower() != ".pt":
        raise ConfigError(f"--weights {weights}: a gnv2 .pt (trained weights) is needed to prune")
    model, ckpt = load_weights(parent_path)
    teacher_path = str(parent_path) if teacher == "parent" else teacher
    if int(epochs) > 0 and teacher_path and not Path(teacher_path).is_file():
        raise ConfigError(f"--teacher {teacher_path}: file not found (a gnv2 .pt, 'parent' or 'none')")
    imgsz = (ckpt.get("config") or {}).get("imgsz") or 640
    ranks = Ranks()
    folder = Path(ranks.from_main(lambda: str(next_run_dir(out, name))))
    if ranks.is_main:
        folder.mkdir(parents=True)
    before = dict(params=count_params(model), gflops=round(count_gflops(model, 640), 3))
    record = dict(weights=str(parent_path), target_gflops_ratio=float(gflops), importance=importance,
                  teacher=teacher_path, before=before, steps=[], world_size=ranks.info.world_size)
    current = parent_path
    for k in range(1, int(steps) + 1):
        t0 = time.time()
        step_pt = folder / f"step{k}.pt"
        if ranks.is_main:  # rank 0 prunes; the others wait for its file
            step_ratio = float(gflops) ** (k / int(steps)) / float(gflops) ** ((k - 1) / int(steps))
            reached = prune_model(model, step_ratio, importance, source=str(current))
            save_weights(model, step_pt, half=False, extra={"config": {"imgsz": imgsz}})
        ranks.from_main(lambda: None)  # a barrier: step{k}.pt is written
        if not ranks.is_main:
            model, _ = load_weights(step_pt)
            reached = None
        entry = dict(step=k, gflops=round(count_gflops(model, 640), 3), ratio_of_step=reached and round(reached, 4),
                     prune_s=round(time.time() - t0, 1))
        if ranks.is_main:
            log(f"prune step {k}/{steps}: {entry['gflops']} GFLOPs ({entry['gflops'] / before['gflops']:.2f}x the parent)")
        current = step_pt
        if int(epochs) > 0:  # under torchrun the trainer joins the group opened here, and leaves it open
            current = fine_tune(step_pt, data, epochs, teacher_path, folder, k, imgsz, train_overrides)
            model, _ = load_weights(current)
            entry["fine_tune_s"] = round(time.time() - t0 - entry["prune_s"], 1)
            entry["run"] = str(Path(current).parent.parent)
        record["steps"].append(entry)
    if not ranks.is_main:
        ranks.release()
        return folder
    final = folder / "pruned.pt"
    shutil.copyfile(current, final)
    record["after"] = dict(params=count_params(model), gflops=round(count_gflops(model, 640), 3))
    if latency:
        record["latency"] = measure(parent_path, final, imgsz)
    atomic_write_text(folder / "prune.json", json.dumps(record, indent=2) + "\n")
    ranks.release()
    return folder


class Ranks:
    """torchrun's ranks as ``prune`` needs them: rank 0's answer for all, over one process group opened at the
    first call and closed by ``release`` at the end (the fine-tunes' trainers use it as they find it).
    A single process: every call is a no-op."""

    def __init__(self):
        from gnv2.train import ddp

        self.ddp, self.info = ddp, ddp.env_info()
        self.is_main = self.info.is_main

    def from_main(self, make):
        """``make()`` on rank 0, its result on every rank (the call is also a barrier)."""
        if not self.info.enabled:
            return make()
        self.ddp.init_distributed(self.info, torch.device("cpu"))
        return self.ddp.broadcast_object(make() if self.is_main else None, self.info)

    def release(self):
        if self.info.enabled:
            self.ddp.cleanup()


def fine_tune(step_pt, data, epochs, teacher_path, folder, k, imgsz, overrides):
    """One short ``gnv2 train`` of a step's .pt; its best.pt (else last.pt)."""
    from gnv2.train import train

    settings = dict(dict(imgsz=imgsz, teacher=teacher_path), **overrides)
    run = train(str(step_pt), data, epochs=int(epochs), out=str(folder), name=f"finetune{k}", exist_ok=True,
                **settings)
    best = Path(run) / "weights" / "best.pt"
    return best if best.is_file() else Path(run) / "weights" / "last.pt"


def measure(parent, pruned, imgsz):
    """ONNX Runtime latency (ms) of parent and pruned, timed round-robin in this process."""
    from gnv2.export.bench import onnx_latency

    models = {str(p): (load_weights(p)[0], imgsz) for p in (parent, pruned)}
    return onnx_latency(models, formats=("onnx",))
