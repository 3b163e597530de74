"""The resolved training config: defaults < --config FILE < keyword/CLI overrides.

Every key must exist in ``configs/train/default.yaml``: a typo is an error naming the file and line,
not a silently ignored setting.
"""

from pathlib import Path

import yaml

from gnv2.utils.checks import check_count, check_device, check_out_dir, check_positive
from gnv2.utils.defaults import load_defaults
from gnv2.utils.errors import ConfigError

CONV_KERNELS = ("auto", "direct", "row-depthwise", "winograd")  # see gnv2.train.kernel_choice


def _line_of(text: str, key: str):
    for i, line in enumerate(text.splitlines(), 1):
        if line.split(":", 1)[0].strip() == key:
            return i
    return None


def read_config_file(path) -> dict:
    """A user's train YAML (a subset of the default keys)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: train config not found")
    text = path.read_text()
    try:
        cfg = yaml.safe_load(text) or {}
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark else ""
        raise ConfigError(f"{path}:{where} not valid YAML: {getattr(e, 'problem', e)}") from None
    if not isinstance(cfg, dict):
        raise ConfigError(f"{path}: expected a mapping of hyper-parameters, got {type(cfg).__name__}")
    cfg.pop("stopped_early", None)  # args.yaml's record of a patience stop, not a setting: reusable as --config
    defaults = load_defaults()
    for key in cfg:
        if key not in defaults and key not in ("model", "data"):
            raise ConfigError(f"{path} line {_line_of(text, key)}: unknown hyper-parameter {key!r}")
    return cfg


def _coerce(key, value, default, source):
    """Match the type of the default (int/float/bool/str), so 'epochs: 3.0' or '--lr0 1e-3' just work."""
    if value is None or default is None:
        return value
    try:
        if isinstance(default, bool):
            if isinstance(value, str):
                if value.lower() not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(value)
                return value.lower() in ("true", "1", "yes")
            return bool(value)
        if isinstance(default, int):
            f = float(value)
            if f != int(f):
                raise ValueError(value)
            return int(f)
        if isinstance(default, float):
            return float(value)
    except (TypeError, ValueError):
        kind = type(default).__name__
        raise ConfigError(f"{source}: {key}={value!r} is not {'an' if kind == 'int' else 'a'} {kind}") from None
    return value


def given_keys(config_file=None, **overrides) -> set:
    """The keys a user set (in ``config_file`` or as overrides): what ``optimizer: auto`` must not change."""
    keys = {k for k, v in overrides.items() if v is not None}
    if config_file:
        keys |= set(read_config_file(config_file))
    return {k.replace("-", "_") for k in keys}


def resolve_config(config_file=None, **overrides) -> dict:
    """defaults, then ``config_file``, then ``overrides`` (None values leave the key as it is)."""
    defaults = load_defaults()
    cfg = dict(defaults)
    layers = []
    if config_file:
        layers.append((str(config_file), read_config_file(config_file)))
    layers.append(("override", {k: v for k, v in overrides.items() if v is not None}))
    for source, layer in layers:
        for key, value in layer.items():
            key = key.replace("-", "_")
            if key not in defaults and key not in ("model", "data"):
                raise ConfigError(f"{source}: unknown hyper-parameter {key!r}")
            cfg[key] = _coerce(key, value, defaults.get(key), source)
    _check(cfg)
    return cfg


def _check(cfg):
    for key in ("epochs", "imgsz", "batch"):
        if cfg[key] < 1:
            raise ConfigError(f"{key} must be >= 1, got {cfg[key]}")
    if cfg["imgsz"] % 32:
        raise ConfigError(f"imgsz must be a multiple of 32 (the largest stride), got {cfg['imgsz']}")
    if str(cfg["optimizer"]).lower() not in ("auto", "sgd", "adamw"):
        raise ConfigError(f"optimizer: {cfg['optimizer']!r} is not supported; use auto, SGD or AdamW")
    if str(cfg["conv_kernel"]).lower() not in CONV_KERNELS:
        raise ConfigError(f"conv_kernel: {cfg['conv_kernel']!r} is not supported; use {', '.join(CONV_KERNELS)}")
    check_device(cfg["device"])  # the checks the CLI and the other entry points share (gnv2.utils.checks)
    check_count(cfg["workers"], "workers", 0)
    check_positive(cfg["lr0"], "lr0")
    check_out_dir(cfg["out"])
