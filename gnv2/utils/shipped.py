"""The YAML files that ship inside the package (``gnv2/configs/...``), found by name from any folder.

A checkout has ``configs -> gnv2/configs``, so ``configs/models/yolov8.yaml`` works there as a relative
path; an installed package has no such folder in the user's working directory. One rule, for grids and
model YAMLs alike: an existing path as given always wins; otherwise ``configs/<sub>/X.yaml`` is read as
the shipped file, and a bare ``X`` or ``X.yaml`` as ``configs/<folder>/X.yaml``.
"""

import os
from pathlib import Path

CONFIGS_DIR = Path(__file__).resolve().parents[1] / "configs"
YAML_SUFFIXES = (".yaml", ".yml")


def shipped_config(name, folder: str):
    """The path to read for ``name``: itself when it exists, else the shipped file it names; None if neither."""
    path = Path(name)
    if os.path.exists(path):  # as given (a folder too: its reader says what is wrong); os.path: False, not
        return path           # an error, for a name too long or with a NUL
    if path.is_absolute():
        return None
    parts = path.parts
    if len(parts) > 1 and parts[0] == "configs":
        candidate = CONFIGS_DIR.joinpath(*parts[1:])
    elif len(parts) == 1:
        candidate = CONFIGS_DIR / folder / (parts[0] if path.suffix in YAML_SUFFIXES else f"{parts[0]}.yaml")
    else:
        return None
    return candidate if os.path.isfile(candidate) else None


def shipped_names(folder: str):
    """The shipped YAML names of ``configs/<folder>`` (for "known: ..." hints)."""
    return sorted(p.stem for p in (CONFIGS_DIR / folder).glob("*.yaml"))
