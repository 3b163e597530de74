"""The one door to a model file: a zoo name | a model YAML | a gnv2 ``.pt`` | an ``.onnx`` | an ``.engine``.

``load_model`` gives the PyTorch model (to train, export or time) with the image size its checkpoint was
trained at; ``open_backend`` gives a runner of any model file with its metadata (names, stride, size) for
the deploy runtime; ``open_predictor`` gives what evaluation scores. Training, evaluation, export and
the benchmarks all come through here, so a weights file is read, checked and sized one way.
"""

import os
from dataclasses import dataclass
from pathlib import Path

from torch import nn

from gnv2.models import build_model, resolve
from gnv2.models.io import load_weights
from gnv2.runtime.backends import OnnxBackend, OnnxPredictor, TorchBackend, resolve_imgsz
from gnv2.utils.checks import check_imgsz
from gnv2.utils.errors import ConfigError, UserError

EXPORT_SUFFIXES = (".onnx", ".engine")
TRAINED_WEIGHTS = ("a .pt from `gnv2 train --model {model} ...` (runs/train/exp/weights/best.pt), "
                   "its `gnv2 export` .onnx, or reference weights (yolov8s.pt ...) converted with `gnv2 convert`")


@dataclass
class LoadedModel:
    model: nn.Module  # a DetectionModel
    path: Path = None  # the weights file it came from (None: a module, a zoo name or a YAML)
    imgsz: int = None  # the size it was trained at, when its checkpoint records a run's config
    conf: float = None  # the best-F1 confidence its training saved (the deploy default), when it did


def trained_imgsz(ckpt):
    """The image size a checkpoint's run trained at; None for weights saved outside a training run."""
    return (ckpt.get("config") or {}).get("imgsz")


def load_model(spec, names=None) -> LoadedModel:
    """A DetectionModel from a module, a gnv2 ``.pt``, a zoo name or a model YAML.

    With ``names`` the model is for those classes: a zoo name or YAML is built for them, a module or a
    ``.pt`` (fine-tuning) must have as many classes and takes the names. Without, a zoo name or YAML
    has its file's classes and random weights (benchmarks, smoke tests).
    """
    suffix = Path(str(spec)).suffix.lower()
    if isinstance(spec, nn.Module):
        loaded = LoadedModel(spec)
    elif suffix == ".pt":
        model, ckpt = load_weights(spec)
        loaded = LoadedModel(model, Path(spec), trained_imgsz(ckpt), ckpt.get("conf"))
    elif suffix in EXPORT_SUFFIXES:
        raise UserError(f"{spec}: an exported file holds no PyTorch model; give the .pt it was made from")
    else:
        return LoadedModel(build_model(str(spec), nc=len(names) if names else None, names=names))
    if names is not None:
        if loaded.model.nc != len(names):
            raise ConfigError(f"model has {loaded.model.nc} classes but the data has {len(names)}: {names} (to "
                              f"fine-tune weights onto other classes: gnv2 train model=FILE.pt, class outputs rebuilt)")
        loaded.model.names = list(names)
    return loaded


def open_backend(path, threads=None, providers=None, imgsz=None):
    """The runner of a model file by its suffix: .onnx (onnxruntime), .engine (TensorRT) or .pt (PyTorch)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".onnx":
        return OnnxBackend(path, threads=threads, providers=providers)
    if suffix == ".engine":
        from gnv2.runtime.engine import EngineBackend

        return EngineBackend(path)
    if suffix == ".pt":
        return TorchBackend(load_model(path), threads=threads, imgsz=imgsz)
    raise UserError(not_weights(path, ".onnx, .engine or .pt"))


def open_predictor(weights, device, imgsz=None):
    """(predictor, names, input size, end2end) to score: a gnv2 .pt on ``device`` or a raw .onnx.

    The size is ``imgsz`` when given (checked against the model's stride, and against an export's fixed
    input), else the size the checkpoint trained at or the export was made for (None: unknown).
    """
    suffix = Path(weights).suffix.lower()
    if suffix == ".onnx":
        runner = OnnxPredictor(weights)
        return runner, runner.names, resolve_imgsz(imgsz, runner.meta, weights), runner.end2end
    if suffix != ".pt":
        raise UserError(not_weights(weights, "a .pt or .onnx"))
    loaded = load_model(weights)
    model = loaded.model
    size = loaded.imgsz if imgsz is None else check_imgsz(imgsz, int(model.stride.max()))
    return model.to(device), list(model.names), size, bool(model.end2end)


def is_zoo_name(text):
    try:
        resolve(text)
        return True
    except (UserError, OSError):
        return False


def not_weights(path, expected):
    """Why ``path`` is no runnable weights file, and what to give instead: a zoo name or a model YAML
    builds a model with random weights (fine to train or export, useless to detect with)."""
    text, model = str(path), "NAME"
    exists = os.path.exists(text)  # os.path, not Path: False (not OSError) for a name too long
    if os.path.isdir(text):
        best = next((c for c in (Path(text, "weights", "best.pt"), Path(text, "best.pt")) if c.is_file()), None)
        what = "a folder, not a weights file" + (f" (it holds {best}: give that)" if best else "")
    elif text.lower().endswith((".yaml", ".yml")):
        what, model = "a model YAML (an architecture with random weights, nothing to detect with)", text
    elif not exists and is_zoo_name(text):
        what, model = "a zoo model name (random weights, nothing to detect with)", text
    elif not exists:
        what = "no such file (nor a zoo model name)"
    else:
        what = f"unknown weights kind {Path(text).suffix.lower() or '(no suffix)'!r}"
    return f"--weights {text}: {what}; expected {expected} trained weights: " + TRAINED_WEIGHTS.format(model=model)
