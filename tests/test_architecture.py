"""The house's import rule, checked on the source: every ``import`` of every module, the ones inside
functions included, points down the rooms (see docs/architecture.md).

    utils < models, augment < datasets < runtime < eval < train, export < prune < ablate < api < cli

A room may import the rooms below it, never one above it or beside it; ``gnv2`` itself (the package
``__init__``: ``__version__`` and lazy names) and ``gnv2.utils`` are open to all.
"""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "gnv2"

# room -> the rooms of ours it may import (besides itself, gnv2.utils and the top package)
ALLOWED = {
    "utils": set(),
    "models": set(),
    "augment": set(),
    "datasets": {"augment"},
    "runtime": {"models", "datasets", "augment"},
    "eval": {"runtime", "models", "datasets", "augment"},
    "train": {"eval", "runtime", "models", "datasets", "augment"},
    "export": {"eval", "runtime", "models", "datasets", "augment"},
    "prune": {"train", "export", "eval", "runtime", "models", "datasets", "augment"},  # fine-tunes, latency
    "ablate": {"prune", "train", "export", "eval", "runtime", "models", "datasets", "augment"},  # export: latency columns
    "api": {"ablate", "prune", "train", "export", "eval", "runtime", "models", "datasets", "augment"},  # gnv2.Model
    "cli": {"api", "ablate", "prune", "train", "export", "eval", "runtime", "models", "datasets", "augment"},
    "gnv2": set(),  # the package __init__: lazy names only
}
TOP_LEVEL = {"__init__": "gnv2", "__main__": "cli"}  # files directly under gnv2/


def room_of(module_path: Path) -> str:
    rel = module_path.relative_to(PACKAGE)
    return rel.parts[0] if len(rel.parts) > 1 else TOP_LEVEL[rel.stem]


def imported_modules(path: Path):
    """(line, 'gnv2.x.y') for every absolute or relative import of a gnv2 module in ``path``."""
    package = ".".join(("gnv2",) + path.relative_to(PACKAGE).parent.parts)
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                yield node.lineno, ".".join(base + ([node.module] if node.module else []))
            else:
                yield node.lineno, node.module


def import_edges():
    """[(file:line, importing room, imported room)] over the whole package."""
    edges = []
    for path in sorted(PACKAGE.rglob("*.py")):
        room = room_of(path)
        for line, module in imported_modules(path):
            parts = module.split(".")
            if parts[0] != "gnv2" or len(parts) == 1:
                continue
            edges.append((f"{path.relative_to(PACKAGE.parent)}:{line}", room, parts[1]))
    return edges


def test_every_import_points_down_the_house():
    edges = import_edges()
    assert len(edges) > 200 and {room for _, room, _ in edges} >= set(ALLOWED) - {"utils", "gnv2"}
    wrong = [(where, f"{room} -> {target}") for where, room, target in edges
             if target not in ALLOWED[room] | {room, "utils"} and target in ALLOWED]
    assert wrong == []


def test_the_issue_12_arrows_are_gone():
    """The arrows this layout removed, spelled out: train/eval never reach export, models reach nothing
    above it, the runtime reaches neither train, eval nor export."""
    edges = import_edges()
    banned = {("train", "export"), ("eval", "export"), ("runtime", "train"), ("runtime", "eval"),
              ("runtime", "export"), ("models", "train"), ("models", "eval"), ("models", "export"),
              ("models", "runtime")}
    assert [(where, room, target) for where, room, target in edges if (room, target) in banned] == []


def test_the_walker_sees_function_level_and_relative_imports(tmp_path):
    """A check that cannot see an import inside a function, or a ``from .. import``, would pass vacuously."""
    lines = {module for _, module in imported_modules(PACKAGE / "eval" / "metrics.py")}
    assert "gnv2.eval.curves" in lines or "gnv2.eval" in lines  # ``from . import curves``
    inner = {module for _, module in imported_modules(PACKAGE / "train" / "__init__.py")}
    assert "gnv2.train.trainer" in inner  # imported inside train()
