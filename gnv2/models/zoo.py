"""Model names -> YAML files: ``yolov8s`` is ``configs/models/yolov8.yaml`` at scale ``s``; a file named
exactly like the model (``yolov8s-ghostnetv2.yaml``) or an alias (``gnv2``) wins; a path works too, and a
YAML name that is no path is a shipped file or a zoo name + ``.yaml`` (gnv2.utils.shipped)."""

import os
import re
from functools import lru_cache
from pathlib import Path

import yaml

from gnv2.models.model import DetectionModel
from gnv2.models.parser import load_model_yaml
from gnv2.utils.errors import ConfigError, UserError
from gnv2.utils.shipped import CONFIGS_DIR, shipped_config

MODELS_DIR = CONFIGS_DIR / "models"
_SCALED = re.compile(r"^(?P<family>[a-z]+v?\d+)(?P<scale>[nsmlx])(?P<rest>(-.*)?)$")


@lru_cache(maxsize=1)
def aliases():
    path = MODELS_DIR / "aliases.yaml"
    return yaml.safe_load(path.read_text()) or {} if path.is_file() else {}


def resolve(name):
    """(yaml path, scale letter or None, canonical model name) for a zoo name or a YAML.

    A YAML name is an existing path first, then a shipped file (``configs/models/yolov8.yaml`` or
    ``yolov8s-ghostnetv2.yaml`` from any folder), then a zoo name + ``.yaml`` (``yolov8n.yaml`` is
    ``yolov8n``: the reference's way to build a model from scratch by name)."""
    name = str(name)
    if name.endswith((".yaml", ".yml")) or os.path.isfile(name):  # os.path: False for a name too long
        path = shipped_config(name, "models")
        if path is not None:
            m = _SCALED.match(path.stem)
            return path, (m.group("scale") if m else None), path.stem
        zoo = _zoo_entry(Path(name).stem) if len(Path(name).parts) == 1 else None
        if zoo is None:
            raise UserError(f"model YAML not found: {name} (nor a shipped model YAML or zoo name + .yaml; "
                            f"known: {', '.join(list_models())})")
        return zoo
    zoo = _zoo_entry(name)
    if zoo is None:
        raise UserError(f"unknown model {aliases().get(name, name)!r}; known: {', '.join(list_models())}")
    return zoo


def _zoo_entry(name):
    """(yaml path, scale, name) of a zoo name or alias; None when the zoo has no such model."""
    name = aliases().get(name, name)
    exact = MODELS_DIR / f"{name}.yaml"
    if os.path.isfile(exact):
        return exact, None, name
    m = _SCALED.match(name)
    if m:
        path = MODELS_DIR / f"{m.group('family')}{m.group('rest')}.yaml"
        if os.path.isfile(path):
            return path, m.group("scale"), name
    return None


def list_models():
    """Every zoo name: each scale of each scaled family file, each single-model file, and the aliases."""
    names = []
    for path in sorted(MODELS_DIR.glob("*.yaml")):
        if path.stem == "aliases":
            continue
        cfg = yaml.safe_load(path.read_text()) or {}
        m = re.match(r"^(?P<family>[a-z]+v?\d+)(?P<rest>(-.*)?)$", path.stem)
        if cfg.get("scales") and m and not _SCALED.match(path.stem):
            names += [f"{m.group('family')}{s}{m.group('rest')}" for s in cfg["scales"]]
        else:
            names.append(path.stem)
    return names + sorted(aliases())


def build_model(model, nc=None, names=None):
    """Build a detector from a zoo name (``"yolov8s"``, ``"gnv2"``) or a YAML path."""
    if nc is not None and int(nc) < 1:
        raise UserError(f"nc must be >= 1, got {nc}")
    path, scale, canonical = resolve(model)
    cfg, lines = load_model_yaml(path)
    scale = scale or cfg.get("scale")
    try:
        return DetectionModel(cfg, nc=nc, names=names, scale=scale, source=path, lines=lines,
                              model_name=str(model) if not str(model).endswith((".yaml", ".yml")) else canonical)
    except ValueError as e:
        raise ConfigError(f"{path}: {e}") from None


def model_from_config(cfg: dict, names=None, model_name=None):
    """Rebuild a model from the resolved config stored in a weights file."""
    return DetectionModel(cfg, nc=cfg["nc"], names=names, scale=cfg.get("scale"), model_name=model_name)
