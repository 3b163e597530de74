"""The one door to a model file: a zoo name | a model YAML | a gnv2 ``.pt`` | an ``.onnx`` | an OpenVINO
``.xml`` | an ``.engine``.

``load_model`` gives the PyTorch model (to train, export or time) with the image size its checkpoint was
trained at; ``open_backend`` gives a runner of any model file (by the table of formats,
``gnv2.runtime.formats``) with its metadata and its deploy card (``gnv2.runtime.card``: names, stride,
size, thresholds); ``open_predictor`` gives what evaluation scores. Training, evaluation, export and the
benchmarks all come through here, so a weights file is read, checked and sized one way.
"""

import os
from dataclasses import dataclass
from pathlib import Path

from torch import nn

from gnv2.models import build_model, resolve
from gnv2.models.io import load_weights
from gnv2.runtime.backends import OnnxPredictor, TorchBackend, resolve_imgsz
from gnv2.runtime.card import card_from_meta
from gnv2.runtime.formats import open_file
from gnv2.runtime.metadata import build_metadata
from gnv2.utils.checks import check_imgsz
from gnv2.utils.defaults import load_deploy_defaults
from gnv2.utils.errors import ConfigError, UserError

EXPORT_SUFFIXES = (".onnx", ".engine", ".xml")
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


def model_card(loaded, imgsz=None, fmt="torch"):
    """The deploy card of a loaded model: its trained size (else ``imgsz``, else the deploy default) and
    saved best-F1 confidence; what the exporter writes into every format's metadata."""
    model = loaded.model
    if imgsz is None:
        imgsz = loaded.imgsz or load_deploy_defaults()["imgsz"]
    size = check_imgsz(imgsz, int(model.stride.max()))
    return card_from_meta(build_metadata(model, size, fmt, batch=1, dynamic=fmt == "torch", conf=loaded.conf))


def open_torch(path, threads=None, imgsz=None):
    """A gnv2 .pt run by PyTorch (the table's torch runner), sized by its card unless ``imgsz`` is given."""
    loaded = load_model(path)
    return TorchBackend(loaded, model_card(loaded, imgsz).size, threads=threads)


def open_backend(path, threads=None, providers=None, imgsz=None, precision=None):
    """The runner of a model file by its suffix (the table of formats: .onnx, .xml, .engine, .pt), with
    ``.card``, its deploy card, and ``.precision``, chosen from the CPU's flags unless given."""
    runner = open_file(path, threads=threads, providers=providers, imgsz=imgsz, precision=precision)
    if runner is None:
        raise UserError(not_weights(path, ".onnx, .engine or .pt (or an OpenVINO .xml)"))
    runner.card = card_from_meta(runner.meta)
    return runner


def file_card(path):
    """The deploy card of any model file, as ``open_backend`` builds it (the file is loaded once)."""
    return open_backend(path, threads=1).card


def open_predictor(weights, device, imgsz=None):
    """(predictor, names, input size, end2end) to score: a gnv2 .pt on ``device`` or a raw .onnx.

    The size is ``imgsz`` when given (checked against the model's stride, and against an export's fixed
    input), else the deploy card's: the size the checkpoint trained at or the export was made for (else
    configs/deploy/defaults.yaml's).
    """
    suffix = Path(weights).suffix.lower()
    if suffix in (".onnx", ".xml"):  # an OpenVINO IR through its backend, at the precision its card picks
        runner = OnnxPredictor(weights, backend=open_backend(weights) if suffix == ".xml" else None)
        return runner, runner.names, resolve_imgsz(imgsz, runner.meta, weights), runner.end2end
    if suffix != ".pt":
        raise UserError(not_weights(weights, "a .pt, .onnx or OpenVINO .xml"))
    loaded = load_model(weights)
    model = loaded.model
    return model.to(device), list(model.names), model_card(loaded, imgsz).size, bool(model.end2end)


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
