"""Grid files: one table (``name``, ``baseline``, ``train``, ``rows``) or ``tables:`` of them.

A file of several tables may carry a shared ``train:`` that each table's own ``train:`` refines, and a
table entry may be the path of a one-table file (``tables: [table3.yaml, ...]``) so the paper grid does
not repeat the per-table files. A row is a model name, or ``{model, label, overrides, teacher, prune}``: ``teacher`` is a gnv2 .pt or the
label of another row of the table (trained first, its weights teach this row: ``gnv2 train --teacher``);
``prune`` (``{gflops, steps, epochs, importance}``, as ``gnv2 prune``) prunes the row's trained weights and
fine-tunes them, distilled from the row's teacher or else from the unpruned weights. Mistakes are
ConfigErrors naming the file, the table, the row and (where YAML knows it) the line.
"""

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from gnv2.utils.defaults import load_defaults
from gnv2.utils.errors import ConfigError
from gnv2.utils.shipped import shipped_config, shipped_names
from gnv2.utils.yaml_io import LineDict, read_yaml

PAPER_GRID = Path(__file__).resolve().parents[1] / "configs" / "ablation" / "paper.yaml"  # the paper's Tables 3-6
TABLE_KEYS = ("name", "title", "baseline", "train", "rows")
ROW_KEYS = ("model", "label", "overrides", "teacher", "prune")
PRUNE_KEYS = {"gflops": float, "steps": int, "epochs": int, "importance": str}  # gnv2 prune's options
RESERVED_SETTINGS = ("model", "data", "out", "name", "exist_ok", "resume")  # the runner owns these
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class GridRow:
    model: str               # zoo name, or an absolute YAML path
    label: str               # shown in the report; unique in its table
    overrides: dict = field(default_factory=dict)
    line: int = None         # line in the grid file, for messages
    teacher: str = None      # another row's label, or an absolute .pt path
    prune: dict = None       # gnv2 prune's options (gflops, steps, epochs, importance), or None


@dataclass(frozen=True)
class GridTable:
    name: str
    title: str
    baseline: str            # label of the baseline row
    train: dict              # shared train settings, refined by the table's own train:
    rows: tuple
    source: str              # the file it came from


@dataclass(frozen=True)
class Grid:
    tables: tuple
    source: str


def _read_yaml(path: Path):
    """The grid file through the one YAML reader (gnv2.utils.yaml_io): mappings remember their line."""
    return read_yaml(path, "grid file")


def _where(path, obj=None, table=None, row=None):
    parts = [str(path)]
    if table is not None:
        parts.append(f"table {table!r}")
    if row is not None:
        parts.append(f"row {row}")
    line = getattr(obj, "line", None)
    if line:
        parts.append(f"line {line}")
    return ", ".join(parts)


def check_settings(settings, where: str) -> dict:
    """Train settings must be keys of configs/train/default.yaml; the runner's own keys are refused."""
    if settings is None:
        return {}
    if not isinstance(settings, dict):
        raise ConfigError(f"{where}: train settings must be a mapping, got {type(settings).__name__}")
    known = load_defaults()
    for key in settings:
        k = str(key).replace("-", "_")
        if k in RESERVED_SETTINGS:
            raise ConfigError(f"{where}: {key!r} is set by the grid runner and cannot be overridden")
        if k not in known:
            raise ConfigError(f"{where}: unknown train setting {key!r} (see configs/train/default.yaml)")
    return {str(k).replace("-", "_"): v for k, v in settings.items()}


def _grid_relative_yaml(model, base_dir: Path) -> str:
    """A YAML path is made absolute (relative to the grid file first, then the working folder)."""
    if model.endswith((".yaml", ".yml")):
        for candidate in (base_dir / model, Path(model)):
            if candidate.is_file():
                return str(candidate.resolve())
    return model


def _parse_row(raw, index, path, table):
    where = _where(path, raw, table, index)
    if isinstance(raw, str):
        raw = LineDict(model=raw)
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: a row is a model name or a mapping with 'model', got {raw!r}")
    unknown = [k for k in raw if k not in ROW_KEYS]
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (a row has {', '.join(ROW_KEYS)})")
    model = raw.get("model")
    if not isinstance(model, str) or not model.strip():
        raise ConfigError(f"{where}: 'model' must be a zoo name or a model YAML path")
    label = raw.get("label", model)
    if not isinstance(label, str) or not label.strip():
        raise ConfigError(f"{where}: 'label' must be a non-empty string")
    overrides = check_settings(raw.get("overrides"), f"{where}: overrides")
    if raw.get("teacher") is not None and "teacher" in overrides:
        raise ConfigError(f"{where}: give the teacher once, as the row's 'teacher' (not also in overrides)")
    return GridRow(model=_grid_relative_yaml(model.strip(), Path(path).parent), label=label.strip(),
                   overrides=overrides, line=getattr(raw, "line", None),
                   teacher=_parse_teacher(raw.get("teacher"), where, Path(path).parent),
                   prune=_parse_prune(raw.get("prune"), where))


def _parse_teacher(teacher, where, base_dir):
    """A .pt path (made absolute; it must exist) or a row label (checked once the table is read)."""
    if teacher is None:
        return None
    if not isinstance(teacher, str) or not teacher.strip():
        raise ConfigError(f"{where}: 'teacher' must be a row label or a gnv2 .pt path, got {teacher!r}")
    teacher = teacher.strip()
    if not teacher.endswith(".pt"):
        return teacher
    for candidate in (base_dir / teacher, Path(teacher)):
        if candidate.is_file():
            return str(candidate.resolve())
    raise ConfigError(f"{where}: teacher {teacher}: file not found (relative to the grid file or the working folder)")


def _parse_prune(prune, where):
    """``{gflops: 0.6, steps: 2, epochs: 1, importance: l2}`` checked here, so a typo fails before any row trains."""
    if prune is None:
        return None
    if not isinstance(prune, dict):
        raise ConfigError(f"{where}: 'prune' must be a mapping such as {{gflops: 0.6}}, got {prune!r}")
    unknown = [k for k in prune if k not in PRUNE_KEYS]
    if unknown:
        raise ConfigError(f"{where}: prune: unknown key {unknown[0]!r} (prune has {', '.join(PRUNE_KEYS)})")
    out = {}
    for key, kind in PRUNE_KEYS.items():
        if key not in prune:
            continue
        value = prune[key]
        if isinstance(value, bool) or not isinstance(value, (int, float) if kind is float else kind):
            raise ConfigError(f"{where}: prune: {key} must be {'a number' if kind is float else kind.__name__}, "
                              f"got {value!r}")
        out[key] = kind(value)
    if "gflops" not in out or not 0 < out["gflops"] < 1:
        raise ConfigError(f"{where}: prune: gflops (a ratio of the model's GFLOPs between 0 and 1) is required")
    if out.get("steps", 1) < 1 or out.get("epochs", 1) < 1:
        raise ConfigError(f"{where}: prune: steps and epochs must be >= 1 (a grid row is scored after its fine-tune)")
    return out


def _check_teachers(rows, path, name):
    """Every row-label teacher names another row of the table, and no chain of teachers closes on itself."""
    labels = {r.label: r for r in rows}
    for i, row in enumerate(rows, 1):
        if row.teacher is None or row.teacher.endswith(".pt"):
            continue
        if row.teacher not in labels or row.teacher == row.label:
            raise ConfigError(f"{_where(path, row, name, i)}: teacher {row.teacher!r} is not another row of the table "
                              f"({', '.join(r.label for r in rows if r is not row)}) nor a .pt file")
        seen, at = {row.label}, labels[row.teacher]
        while at.teacher in labels:
            if at.teacher in seen:
                raise ConfigError(f"{_where(path, row, name, i)}: the teachers of {row.label!r} form a cycle "
                                  f"through {at.teacher!r}")
            seen.add(at.label)
            at = labels[at.teacher]


def _parse_table(raw, path, default_name, shared_train):
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: a table is a mapping with 'rows', got {type(raw).__name__}")
    name = str(raw.get("name", default_name or ""))
    where = _where(path, raw, name or None)
    unknown = [k for k in raw if k not in TABLE_KEYS]
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (a table has {', '.join(TABLE_KEYS)})")
    if not _SAFE_NAME.match(name):
        raise ConfigError(f"{where}: table 'name' must be letters, digits, '.', '_' or '-', got {name!r}")
    rows_raw = raw.get("rows")
    if not isinstance(rows_raw, list) or not rows_raw:
        raise ConfigError(f"{where}: 'rows' must be a non-empty list")
    rows = tuple(_parse_row(r, i + 1, path, name) for i, r in enumerate(rows_raw))
    seen = {}
    for i, row in enumerate(rows, 1):
        if row.label in seen:
            raise ConfigError(f"{_where(path, row, name, i)}: label {row.label!r} is already used by row "
                              f"{seen[row.label]}; give one of them a 'label'")
        seen[row.label] = i
    _check_teachers(rows, path, name)
    baseline = raw.get("baseline", rows[0].label)
    match = [r for r in rows if baseline in (r.label, r.model)]
    if not match:
        raise ConfigError(f"{where}: baseline {baseline!r} is not one of the rows "
                          f"({', '.join(r.label for r in rows)})")
    train = dict(shared_train, **check_settings(raw.get("train"), f"{where}: train"))
    return GridTable(name=name, title=str(raw.get("title", name)), baseline=match[0].label, train=train,
                     rows=rows, source=str(path))


def _table_entries(data, path, shared_train):
    for i, entry in enumerate(data["tables"], 1):
        if isinstance(entry, str):  # a one-table file, relative to this one
            sub = Path(path).parent / entry
            sub_data = _read_yaml(sub)
            if isinstance(sub_data, dict) and "tables" in sub_data:
                raise ConfigError(f"{path}: tables entry {i}: {entry} holds several tables; list a one-table file")
            yield _parse_table(sub_data, sub, sub.stem, shared_train)
        else:
            yield _parse_table(entry, path, None, shared_train)


def load_grid(path) -> Grid:
    """Parse and check a grid file (a path, or a shipped grid by name: ``paper``, ``configs/ablation/paper.yaml``);
    every mistake names the file and row."""
    path = shipped_config(path, "ablation") or Path(path)
    try:
        data = _read_yaml(path)
    except ConfigError as e:
        if os.path.lexists(path):  # only a missing grid gets the hint
            raise
        raise ConfigError(f"{e} (shipped grids, usable by name from any folder: "
                          f"{', '.join(shipped_names('ablation'))})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a grid is a mapping with 'rows' (one table) or 'tables'")
    if ("rows" in data) == ("tables" in data):
        raise ConfigError(f"{path}: give either 'rows' (one table) or 'tables' (several), not "
                          f"{'both' if 'rows' in data else 'neither'}")
    if "rows" in data:
        tables = (_parse_table(data, path, path.stem, {}),)
    else:
        unknown = [k for k in data if k not in ("tables", "train")]
        if unknown:
            raise ConfigError(f"{path}: unknown key {unknown[0]!r} (a grid of tables has 'tables' and 'train')")
        if not isinstance(data["tables"], list) or not data["tables"]:
            raise ConfigError(f"{path}: 'tables' must be a non-empty list")
        shared = check_settings(data.get("train"), f"{path}: train")
        tables = tuple(_table_entries(data, path, shared))
    names = [t.name for t in tables]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise ConfigError(f"{path}: table name {dup!r} is used twice")
    return Grid(tables=tables, source=str(path))
