"""Model YAML -> layers. Reads ``[from, repeats, module, args]`` rows, applies the scale, and asks each
registered module to build itself (see ``registry``). Every error names the file, the row and the problem."""

from dataclasses import dataclass
from pathlib import Path

from torch import nn

from gnv2.models.registry import Scale, get_module
from gnv2.utils.errors import ConfigError
from gnv2.utils.yaml_io import at, check_keys, expect, plain, read_mapping

SECTIONS = ("backbone", "head")
MODEL_KEYS = ("nc", "name", "scale", "scales", "depth_multiple", "width_multiple", "widths", *SECTIONS)
MAX_REPEATS = 100  # a row's repeat count; the zoo's largest is 9 (times the depth multiple)
MAX_CHANNELS = 16384  # any number in a row's arguments; the zoo's largest channel count is 1024


@dataclass
class Row:
    """One YAML row with where it came from (for error messages)."""

    index: int
    section: str
    line: int
    frm: object
    repeats: int
    module: str
    args: list


def load_model_yaml(path):
    """Read a model YAML (gnv2.utils.yaml_io); returns (config of plain dicts and lists, row line numbers).

    Keys, ``nc``, the multipliers and the scales table are checked here, each error naming FILE:LINE."""
    path = Path(path)
    cfg = read_mapping(path, "model YAML")
    check_keys(cfg, MODEL_KEYS, "model YAML")
    if "nc" in cfg and not 1 <= expect(cfg["nc"], int, "nc", at(cfg, "nc")) <= MAX_CHANNELS:
        raise ConfigError(f"{at(cfg, 'nc')}: 'nc' must be from 1 to {MAX_CHANNELS}, got {cfg['nc']}")
    for key in ("depth_multiple", "width_multiple"):
        if key in cfg and not 0 < expect(cfg[key], float, key, at(cfg, key)) <= 16:
            raise ConfigError(f"{at(cfg, key)}: {key!r} must be in (0, 16], got {cfg[key]}")
    for key in ("name", "scale"):
        if cfg.get(key) is not None:
            expect(cfg[key], str, key, at(cfg, key))
    if cfg.get("scales") is not None:
        _check_scales(expect(cfg["scales"], dict, "scales", at(cfg, "scales")))
    lines = {key: list(cfg[key].item_lines) for key in SECTIONS if getattr(cfg.get(key), "item_lines", None)}
    return plain(cfg), lines


def _check_scales(scales):
    for letter, row in scales.items():
        where = at(scales, letter)
        if not (isinstance(row, list) and len(row) == 3):
            raise ConfigError(f"{where}: scale {letter!r} must be [depth, width, max_channels], got {row!r}"[:300])
        depth, width = (expect(v, float, k, where) for k, v in zip(("depth", "width"), row[:2]))
        max_ch = expect(row[2], int, "max_channels", where)
        if not (0 < depth <= 16 and 0 < width <= 16 and 1 <= max_ch <= MAX_CHANNELS):
            raise ConfigError(f"{where}: scale {letter!r}: depth and width must be in (0, 16] and max_channels "
                              f"in 1..{MAX_CHANNELS}, got {row}")


def pick_scale(cfg, scale, source):
    """The Scale for letter ``scale`` (or the file's own multipliers when it has no ``scales``)."""
    scales = cfg.get("scales")
    if scales:
        if scale is None:
            scale = cfg.get("scale") or next(iter(scales))
        if scale not in scales:
            raise ConfigError(f"{source}: scale {scale!r} not in scales {list(scales)}")
        depth, width, max_ch = scales[scale]
        return scale, Scale(float(depth), float(width), int(max_ch))
    return None, Scale(float(cfg.get("depth_multiple", 1.0)), float(cfg.get("width_multiple", 1.0)))


def read_rows(cfg, source, lines=None):
    """Validate the shape of every row before anything is built."""
    lines = lines or {}
    for key in ("nc", *SECTIONS):
        if key not in cfg:
            raise ConfigError(f"{source}: missing key {key!r} (a model YAML needs nc, backbone and head)")
    rows = []
    for section in SECTIONS:
        if not isinstance(cfg[section], list):
            raise ConfigError(f"{source}: {section!r} must be a list of [from, repeats, module, args] rows")
        for j, raw in enumerate(cfg[section]):
            line = lines.get(section, [0] * (j + 1))[j] if j < len(lines.get(section, [])) else 0
            where = _where(source, line, section, j, len(rows))
            if not (isinstance(raw, list) and len(raw) == 4):
                raise ConfigError(f"{where}: expected [from, repeats, module, args], got {raw!r}")
            frm, repeats, module, args = raw
            if not isinstance(module, str):
                raise ConfigError(f"{where}: module name must be a string, got {module!r}")
            if not isinstance(repeats, int) or isinstance(repeats, bool) or not 1 <= repeats <= MAX_REPEATS:
                raise ConfigError(f"{where}: repeats must be an integer from 1 to {MAX_REPEATS}, got {repeats!r}")
            _check_from(frm, len(rows), where)
            _check_args(args, where)
            rows.append(Row(len(rows), section, line, frm, repeats, module, list(args or [])))
    return rows


def _check_args(args, where):
    """Arguments are a list of scalars (nested lists allowed); numbers beyond MAX_CHANNELS would allocate
    gigabytes in a constructor before it could say no."""
    if args is not None and not isinstance(args, list):
        raise ConfigError(f"{where}: args must be a list, got {args!r}"[:300])
    stack = list(args or [])
    while stack:
        a = stack.pop()
        if isinstance(a, list):
            stack += a
        elif isinstance(a, dict) or (isinstance(a, (int, float)) and not abs(a) <= MAX_CHANNELS):
            raise ConfigError(f"{where}: argument {a!r} is out of range (numbers up to {MAX_CHANNELS})"[:300])


def _where(source, line, section, j, index):
    loc = f"{source}:{line}" if line else str(source)
    return f"{loc}: row {index} ({section}[{j}])"


def _check_from(frm, index, where):
    refs = frm if isinstance(frm, list) else [frm]
    if not refs or not all(isinstance(r, int) and not isinstance(r, bool) for r in refs):
        raise ConfigError(f"{where}: 'from' must be an integer or a list of integers, got {frm!r}")
    for r in refs:
        target = r if r >= 0 else index + r
        if r >= index or (target < 0 and not (index == 0 and r == -1)):
            raise ConfigError(
                f"{where}: 'from' index {r} points {'forward' if r >= index else 'before the first row'}; "
                f"a row may only use rows 0..{index - 1}"
            )


def _resolve_arg(a, nc):
    if a == "nc":
        return nc
    if a == "None":
        return None
    return a


def build_layers(rows, nc, scale, source):
    """Instantiate every row; returns (ModuleList, indices whose outputs later rows need)."""
    channels, layers, save = [], [], set()
    for row in rows:
        where = _where(source, row.line, row.section, row.index - _section_start(rows, row), row.index)
        cls = get_module(row.module)
        if cls is None:
            raise ConfigError(f"{where}: unknown module {row.module!r}")
        refs = row.frm if isinstance(row.frm, list) else [row.frm]
        ch_in = [channels[r] if r >= 0 else (channels[row.index + r] if channels else 3) for r in refs]
        if row.index == 0:
            ch_in = [3]
        n = scale.repeats(row.repeats)
        args = [_resolve_arg(a, nc) for a in row.args]
        try:
            if n > 1 and not getattr(cls, "scales_depth", False):
                module, c_out = _repeat(cls, ch_in, args, n, scale)
            else:
                module, c_out = cls.from_row(ch_in, args, n, scale)
        except ConfigError:
            raise
        except Exception as e:  # a constructor rejecting its arguments is a config error
            raise ConfigError(f"{where}: cannot build {row.module} with args {row.args}: {e}") from None
        if any(isinstance(c, int) and c < 1 for c in (c_out if isinstance(c_out, (list, tuple)) else [c_out])):
            raise ConfigError(f"{where}: {row.module} with args {row.args} gives {c_out} output channels; "
                              "a row needs at least 1")
        module.f, module.i, module.type = row.frm, row.index, row.module
        save.update(r % row.index for r in refs if r != -1)
        layers.append(module)
        channels.append(c_out)
    return nn.ModuleList(layers), sorted(save)


def _section_start(rows, row):
    return next(r.index for r in rows if r.section == row.section)


def _repeat(cls, ch_in, args, n, scale):
    """A row whose module has no repeat count of its own: n copies in sequence."""
    mods, c = [], ch_in
    for _ in range(n):
        m, c_out = cls.from_row(c, args, 1, scale)
        mods.append(m)
        c = [c_out]
    return nn.Sequential(*mods), c_out
