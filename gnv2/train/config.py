"""The resolved training config: defaults < --config FILE < keyword/CLI overrides.

Every key must exist in ``configs/train/default.yaml``: a typo is an error naming the file and line,
not a silently ignored setting.
"""

import math
from pathlib import Path

from gnv2.train.freeze import freeze_value
from gnv2.utils.checks import (MAX_BATCH, MAX_COUNT, MAX_EPOCHS, MAX_IMGSZ, check_count, check_device, check_imgsz,
                               check_out_dir, check_positive, flag, shown)
from gnv2.utils.defaults import TRAIN_KEY_ALIASES, load_defaults
from gnv2.utils.errors import ConfigError
from gnv2.utils.yaml_io import BOOL_HINT, LineDict, as_bool, at, read_mapping

INT_RANGES = {"epochs": (1, MAX_EPOCHS), "batch": (1, MAX_BATCH), "imgsz": (32, MAX_IMGSZ)}  # others: 0..MAX_COUNT
CONV_KERNELS = ("direct", "row-depthwise", "winograd")  # gnv2.train.kernel_choice.KERNEL_SETS, without torch
RUN_PATHS = ("model", "data", "weights", "cache_dir", "teacher")  # recorded as typed and as resolved (args.yaml 'resolved:')
RECORDS = ("stopped_early", "resolved", "threads", "precision")  # a patience stop; RUN_PATHS made absolute;
# CPU threads; the precision that ran (gnv2.train.amp)


def read_config_file(path) -> dict:
    """A user's train YAML (a subset of the default keys), read by gnv2.utils.yaml_io."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: train config not found")
    cfg = read_mapping(path, "train config", empty_ok=True)
    for record in RECORDS:  # what args.yaml records beside the settings: it stays reusable as --config
        cfg.pop(record, None)
    defaults = load_defaults()
    for key in cfg:
        if key not in defaults and key not in ("model", "data") and key not in TRAIN_KEY_ALIASES:
            raise ConfigError(f"{at(cfg, key)}: unknown hyper-parameter {key!r}")
    return cfg


def canonical_key(key) -> str:
    """``key`` as the defaults name it: ``close-mosaic`` is ``close_mosaic``, ``project`` is ``out``."""
    key = key.replace("-", "_")
    return TRAIN_KEY_ALIASES.get(key, key)


def _key(layer, key, where):
    """``canonical_key(key)``; an alias given beside the name it stands for, in one layer, is refused."""
    name = canonical_key(key)
    if key.replace("-", "_") in TRAIN_KEY_ALIASES and name in layer:
        raise ConfigError(f"{where}: {key!r} is another name for {name!r}; give one of them")
    return name


def _number(value):
    """An int as it is, a finite float, or a string that reads as one; None for anything else."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        return None
    return number if math.isfinite(number) else None


def _coerce(key, value, default, source):
    """Match the type of the default (int/float/bool/str), so 'epochs: 3.0' or '--lr0 1e-3' just work;
    NaN, infinities and lists where a scalar belongs are refused here, for every key."""
    if value is None:
        return value
    source = f"{source}: " if source != "override" else ""  # a flag or keyword argument speaks for itself
    if key == "freeze":  # the one key that takes a list: a count of rows or the rows themselves
        return freeze_value(value, f"{source}{flag(key)}")
    if isinstance(value, (dict, list, tuple, set)):
        raise ConfigError(f"{source}{flag(key)} must be a single value, got {shown(value)}")
    if default is None:
        return value
    if isinstance(default, bool):
        switch = as_bool(value)
        if switch is None:
            raise ConfigError(f"{source}{flag(key)} {shown(value)} is not a boolean; use {BOOL_HINT}")
        return switch
    if isinstance(default, (int, float)):
        number = _number(value)
        if isinstance(default, int) and number is not None and number == int(number):
            return int(number)
        if isinstance(default, float) and number is not None:
            try:
                return float(number)
            except OverflowError:
                pass
        low, high = INT_RANGES.get(key, (0, MAX_COUNT))
        kind = f"a whole number from {low} to {high}" if isinstance(default, int) else "a finite number"
        given = shown(value).strip("'")  # --epochs three, as typed
        raise ConfigError(f"{source}{flag(key)} {given}: expected {kind}") from None
    return value


def given_keys(config_file=None, **overrides) -> set:
    """The keys a user set (in ``config_file`` or as overrides): what ``optimizer: auto`` must not change."""
    keys = {k for k, v in overrides.items() if v is not None}
    if config_file:
        keys |= set(read_config_file(config_file))
    return {canonical_key(k) for k in keys}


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
            where = at(layer, key) if isinstance(layer, LineDict) else source
            key = _key(layer, key, where)
            if key not in defaults and key not in ("model", "data"):
                raise ConfigError(f"{where}: unknown hyper-parameter {key!r}")
            cfg[key] = _coerce(key, value, defaults.get(key), where)
    _check(cfg)
    return cfg


def _check(cfg):
    for key in ("epochs", "imgsz", "batch"):
        if cfg[key] < 1:
            raise ConfigError(f"{key} must be >= 1, got {cfg[key]}")
    if cfg["imgsz"] % 32:
        raise ConfigError(f"imgsz must be a multiple of 32 (the largest stride), got {cfg['imgsz']}")
    check_imgsz(cfg["imgsz"])  # the upper bounds, stated once in gnv2.utils.checks
    check_count(cfg["epochs"], "epochs", 1, MAX_EPOCHS)
    check_count(cfg["batch"], "batch", 1, MAX_BATCH)
    defaults = load_defaults()
    for key, default in defaults.items():  # every other count (seed, patience, nbs, ...) is a 32-bit int >= 0
        if isinstance(default, int) and not isinstance(default, bool) and key not in ("epochs", "imgsz", "batch"):
            check_count(cfg[key], key, 0)
    if str(cfg["optimizer"]).lower() not in ("auto", "sgd", "adamw"):
        raise ConfigError(f"optimizer: {cfg['optimizer']!r} is not supported; use auto, SGD or AdamW")
    if str(cfg["conv_kernel"]).lower() == "auto":
        raise ConfigError("conv_kernel: auto (a timing check at start-up) was removed: it made two runs of one "
                          "command train with different kernels; use direct (the default), row-depthwise or winograd")
    if str(cfg["conv_kernel"]).lower() not in CONV_KERNELS:
        raise ConfigError(f"conv_kernel: {cfg['conv_kernel']!r} is not supported; use {', '.join(CONV_KERNELS)}")
    check_device(cfg["device"])  # the checks the CLI and the other entry points share (gnv2.utils.checks)
    check_count(cfg["workers"], "workers", 0)
    check_positive(cfg["lr0"], "lr0")
    check_positive(cfg["o2o_cls_lr"], "o2o_cls_lr")
    check_positive(cfg["backbone_lr"], "backbone_lr")
    if not 0 < cfg["fraction"] <= 1:
        raise ConfigError(f"fraction {cfg['fraction']:g}: the share of the training images to train on, in (0, 1]")
    check_out_dir(cfg["out"])


def resolved_paths(settings: dict) -> dict:
    """{key: absolute path} for each of RUN_PATHS that names an existing file or folder (a zoo name does not;
    the cache folder may not exist yet): recorded beside the typed values so that a run resumes from anywhere."""
    found = {}
    for key in RUN_PATHS:
        value = settings.get(key)
        if isinstance(value, (str, Path)) and str(value) and (key == "cache_dir" or Path(value).exists()):
            found[key] = str(Path(value).resolve())
    return found


def locate_recorded(saved: dict, source) -> dict:
    """Where a resumed run finds the paths its config ``saved`` recorded (RUN_PATHS): the resolved path
    when it still exists, else the typed one from the current folder; {key: path to use}.

    A data config under neither is one ConfigError naming both; a cache folder under neither is made again
    where it was recorded. The model and weights are not read again on resume (the checkpoint holds the
    model), so they are only kept where they are found, for the records."""
    resolved = saved.get("resolved") if isinstance(saved.get("resolved"), dict) else {}
    located = {}
    for key in RUN_PATHS:
        typed, absolute = saved.get(key) or None, resolved.get(key)
        found = next((str(p) for p in (absolute, typed) if isinstance(p, str) and Path(p).exists()), None)
        if found is None and key == "data":
            recorded = f"at {absolute} (recorded) nor " if absolute else ""
            raise ConfigError(f"{source}: the run's data config is not {recorded}at {typed} (as typed, from "
                              f"{Path.cwd()}); put it back there or resume from the folder the run started in")
        if found is None and key == "cache_dir":
            found = absolute or typed
        if found:
            located[key] = str(found)
    return located
