"""The one reader of every YAML a user gives gnv2: data, model, training config and grid files.

Bytes are read and decoded as UTF-8 here (a latin-1 byte is one line naming the file, line and column),
parsed by a safe loader that refuses duplicate keys (YAML keeps the last one silently) and aliases (a
few bytes of ``*a`` can expand to gigabytes in whoever walks the result), and every mapping and list
comes back remembering its file and line, so callers say ``FILE:LINE`` without parsing twice. The
small schema helpers (``expect``, ``check_keys``) give wrong types and unknown keys one voice.

Booleans have one vocabulary everywhere (YAML files, ``key=value`` arguments, API strings):
``true/false``, ``yes/no``, ``on/off``, in any letter case.
"""

import logging
import math
import numbers
import sys
from pathlib import Path

import yaml

from gnv2.utils.errors import ConfigError

LOG = logging.getLogger("gnv2")
TRUE_WORDS, FALSE_WORDS = ("true", "yes", "on"), ("false", "no", "off")
BOOL_HINT = "true/false, yes/no or on/off"
_MERGE_TAG = "tag:yaml.org,2002:merge"


def as_bool(value):
    """True/False for a bool or a word of the one vocabulary (any case); None for anything else."""
    if isinstance(value, bool):
        return value
    if isinstance(value, str):
        word = value.strip().lower()
        if word in TRUE_WORDS:
            return True
        if word in FALSE_WORDS:
            return False
    return None


class LineDict(dict):
    """A mapping from a YAML file that knows its file, its line and the line of each key."""

    source, line, key_lines = None, None, None


class LineList(list):
    """A list from a YAML file that knows its file, its line and the line of each item."""

    source, line, item_lines = None, None, None


def plain(obj):
    """``obj`` with every LineDict / LineList made a plain dict / list (for what is saved in weights files)."""
    if isinstance(obj, dict):
        return {k: plain(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [plain(v) for v in obj]
    return obj


def at(obj, key=None, index=None, source=None) -> str:
    """``FILE:LINE`` of ``obj`` (of its ``key`` or item ``index`` when given); ``FILE`` when no line is known."""
    source = getattr(obj, "source", None) or source
    line = getattr(obj, "line", None)
    if key is not None and getattr(obj, "key_lines", None):
        line = obj.key_lines.get(key, line)
    if index is not None and getattr(obj, "item_lines", None) and 0 <= index < len(obj.item_lines):
        line = obj.item_lines[index]
    return f"{source}:{line}" if line else str(source)


def decode_utf8(data: bytes, source) -> str:
    """``data`` as text, or a ConfigError naming the line and column of the first byte that is not UTF-8."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        column = e.start - (data.rfind(b"\n", 0, e.start) + 1) + 1
        raise ConfigError(f"{source}:{line}: not UTF-8 text (byte 0x{data[e.start]:02x} at column {column}); "
                          "save the file as UTF-8") from None


def read_text(path, what="file") -> str:
    """A user's text file (a YAML, a .txt image list) decoded as UTF-8, with one-line errors."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} not found") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read {what}: {e.strerror or e}") from None
    except ValueError:  # a NUL character in the path
        raise ConfigError(f"{str(path)!r}: not a usable path for a {what}") from None
    return decode_utf8(data, path)


class _Loader(yaml.SafeLoader):
    """SafeLoader whose mappings and lists remember lines, refusing duplicate keys and aliases."""

    source = None

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise ConfigError(f"{self.source}:{mark.line + 1}: YAML aliases (*name) are not supported; "
                              "write the value out")
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        first = {}
        for key_node, _ in node.value:
            if key_node.tag == _MERGE_TAG:
                continue
            key, line = self.construct_object(key_node, deep=True), key_node.start_mark.line + 1
            try:
                seen = first.get(key)
            except TypeError:  # an unhashable key (a list): SafeLoader refuses it below
                continue
            if seen is not None:
                raise ConfigError(f"{self.source}:{line}: duplicate key {key!r} (first at line {seen})")
            first[key] = line
        return super().construct_mapping(node, deep=deep)


def _construct_map(loader, node):
    m = LineDict(loader.construct_mapping(node, deep=True))
    m.source, m.line = loader.source, node.start_mark.line + 1
    m.key_lines = {}
    for key_node, _ in node.value:
        if isinstance(key_node, yaml.ScalarNode):
            try:
                m.key_lines.setdefault(loader.construct_object(key_node), key_node.start_mark.line + 1)
            except TypeError:
                pass
    return m


def _construct_seq(loader, node):
    s = LineList(loader.construct_sequence(node, deep=True))
    s.source, s.line = loader.source, node.start_mark.line + 1
    s.item_lines = [item.start_mark.line + 1 for item in node.value]
    return s


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_map)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_seq)


def parse_yaml(text: str, source):
    """YAML text -> LineDict / LineList / scalars; every problem is a ConfigError naming ``source``:line."""
    loader = None
    try:
        loader = _Loader(text)  # the reader refuses control characters already here
        loader.source = source
        return loader.get_single_data()
    except yaml.reader.ReaderError as e:
        line = text.count("\n", 0, e.position) + 1
        raise ConfigError(f"{source}:{line}: not valid YAML: character {e.character:#06x} is not allowed "
                          "(a control character)") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
        where = f"{source}:{mark.line + 1}" if mark else str(source)
        problem = getattr(e, "problem", None) or str(e)
        raise ConfigError(f"{where}: not valid YAML: {problem}") from None
    except RecursionError:
        raise ConfigError(f"{source}: not valid YAML: nested too deeply") from None
    except ValueError:  # Python's own cap on int() of a number of thousands of digits
        raise ConfigError(f"{source}: not valid YAML: a number of more than {sys.get_int_max_str_digits()} "
                          "digits") from None
    finally:
        if loader is not None:
            loader.dispose()


def read_yaml(path, what="YAML file"):
    """Read, decode and parse a user's YAML file (see the module docstring)."""
    return parse_yaml(read_text(path, what), Path(path))


def read_mapping(path, what="YAML file", empty_ok=False) -> LineDict:
    """``read_yaml`` for formats whose top level is a mapping (all of ours)."""
    data = read_yaml(path, what)
    if data is None and empty_ok:
        data = LineDict()
        data.source = Path(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a {what} must be a mapping of keys, got {_kind(data)}")
    return data


_KINDS = {int: "an integer", float: "a number", str: "a string", bool: f"a boolean ({BOOL_HINT})",
          list: "a list", dict: "a mapping"}


def _kind(value) -> str:
    for kind in (bool, int, float, str, list, dict):
        if isinstance(value, kind):
            return _KINDS[kind].split(" (")[0]
    return "nothing" if value is None else type(value).__name__


def _finite_float(value):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    try:
        number = float(value)
    except OverflowError:  # an int beyond any float
        return None
    return number if math.isfinite(number) else None


def expect(value, kind, key, where):
    """``value`` when it is of ``kind`` (int, float, str, bool, list, dict), else a ConfigError:
    ``WHERE: 'nc' must be an integer, got 'two'``. Floats must be finite; a bool is no number."""
    ok = value
    if kind is bool:
        ok = as_bool(value)
    elif kind is int:
        ok = value if isinstance(value, int) and not isinstance(value, bool) else None
    elif kind is float:
        ok = _finite_float(value)
    elif not isinstance(value, kind):
        ok = None
    if ok is None:
        raise ConfigError(f"{where}: {key!r} must be {_KINDS[kind]}, got {value!r}"[:400])
    return ok


def check_keys(mapping, allowed, what, warn=False, quiet=()):
    """Refuse (or, with ``warn``, log one warning for) the keys of ``mapping`` not in ``allowed`` (nor ``quiet``)."""
    unknown = [k for k in mapping if k not in allowed and k not in quiet]
    if not unknown:
        return
    key = unknown[0]
    message = f"{at(mapping, key)}: unknown key {key!r} (a {what} has {', '.join(allowed)})"
    if not warn:
        raise ConfigError(message)
    LOG.warning("%s: ignoring unknown key%s %s (a %s has %s)", at(mapping, key), "s" if len(unknown) > 1 else "",
                ", ".join(repr(k) for k in unknown), what, ", ".join(allowed))
