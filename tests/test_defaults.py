"""Every default once: each setting the code reads from a train-settings dict has its value in
configs/train/default.yaml, and no reader carries a fallback value of its own (``hyp.get("box", 7.5)``).

The settings dicts are the names ``hyp``, ``cfg`` and ``self.cfg`` in the rooms that read train settings
(augment, eval, train); elsewhere ``cfg`` is a data or model config. Found statically (ast), so a key read
on a path no test runs is checked too.
"""

import ast
from pathlib import Path

from gnv2.utils.defaults import load_defaults

PACKAGE = Path(__file__).resolve().parents[1] / "gnv2"
ROOMS = ("augment", "eval", "train")
SETTINGS_NAMES = {"hyp", "cfg", "self.cfg"}
RUN_KEYS = {"model", "data"}  # the trainer adds these two to its settings; they have no default


def _name(node):
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
        return f"{node.value.id}.{node.attr}"
    return None


def settings_reads():
    """[(file:line, key, fallback node or None)] of every constant-key read of a settings dict."""
    reads = []
    for room in ROOMS:
        for path in sorted((PACKAGE / room).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                where = f"{path.relative_to(PACKAGE.parent)}:{getattr(node, 'lineno', 0)}"
                if isinstance(node, ast.Subscript) and _name(node.value) in SETTINGS_NAMES:
                    if isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, str):
                        reads.append((where, node.slice.value, None))
                elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get"
                      and _name(node.func.value) in SETTINGS_NAMES and node.args
                      and isinstance(node.args[0], ast.Constant)):
                    reads.append((where, node.args[0].value, node.args[1] if len(node.args) > 1 else None))
    return reads


def test_every_setting_read_has_its_value_in_default_yaml():
    reads = settings_reads()
    assert len({key for _, key, _ in reads}) > 40  # the walker sees the recipe, the loss, augmentation, validation
    defaults = load_defaults()
    missing = [(where, key) for where, key, _ in reads if key not in defaults and key not in RUN_KEYS]
    assert missing == []


def test_no_reader_keeps_a_fallback_value_of_its_own():
    fallbacks = [(where, key, ast.unparse(default)) for where, key, default in settings_reads() if default is not None]
    assert fallbacks == []
