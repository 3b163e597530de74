"""The module registry and the small protocol that lets each module build itself from a YAML row.

Ultralytics' ``parse_model`` decides every module's channels in one long if/elif chain. Here each module
says how its output channels follow from its inputs and arguments (``from_row``), so adding a module
family never touches the parser. Three mixins cover the usual cases; a module with other needs
overrides ``from_row`` itself.
"""

import math
from dataclasses import dataclass

_REGISTRY = {}


def register(cls):
    """Class decorator: make ``cls`` usable by name in model YAML rows."""
    if cls.__name__ in _REGISTRY and _REGISTRY[cls.__name__] is not cls:
        raise ValueError(f"module name {cls.__name__!r} registered twice")
    _REGISTRY[cls.__name__] = cls
    return cls


_PREFIXES = {}


def register_prefix(prefix, resolver):
    """Rows named ``prefix:rest`` (e.g. ``timm:resnet18``) are built by ``resolver(rest)``, which returns an
    object with the ``from_row`` protocol; for families whose members are named by a string, not a class."""
    _PREFIXES[prefix] = resolver


def get_module(name: str):
    """Look a module up by its YAML name; ``nn.Upsample`` and ``Upsample`` are the same row."""
    prefix, sep, rest = name.partition(":")
    if sep and prefix in _PREFIXES:
        return _PREFIXES[prefix](rest)
    key = name[3:] if name.startswith("nn.") else name
    return _REGISTRY.get(key)


def registered_names():
    return sorted(_REGISTRY)


def make_divisible(x, divisor=8):
    """Round channels up to a multiple of ``divisor`` (YOLOv8's width rounding)."""
    return int(math.ceil(x / divisor) * divisor)


@dataclass(frozen=True)
class Scale:
    """Depth/width multipliers of one model scale (n, s, m, ...) and the channel cap."""

    depth: float = 1.0
    width: float = 1.0
    max_channels: int = 1 << 30

    def channels(self, c):
        return make_divisible(min(c, self.max_channels) * self.width, 8)

    def repeats(self, n):
        return max(round(n * self.depth), 1) if n > 1 else n


class ScaledOut:
    """Row args ``[c_out, *rest]``: the first arg is an output width, scaled; ``cls(c_in, c_out, *rest)``."""

    @classmethod
    def from_row(cls, ch, args, n, scale):
        c2 = scale.channels(args[0])
        return cls(ch[0], c2, *args[1:]), c2


class RepeatedBlock:
    """Like ScaledOut, but the row's (depth-scaled) repeat count goes inside: ``cls(c_in, c_out, n, *rest)``."""

    scales_depth = True

    @classmethod
    def from_row(cls, ch, args, n, scale):
        c2 = scale.channels(args[0])
        return cls(ch[0], c2, n, *args[1:]), c2


class SameChannels:
    """Channel-preserving modules (attention gates, PSA): ``cls(c_in, *args)``, output width = input width."""

    @classmethod
    def from_row(cls, ch, args, n, scale):
        return cls(ch[0], *args), ch[0]


class WholeBackbone:
    """A backbone as one row ``[width (timm: the model name), taps, family options...]``.

    It takes the RGB image, runs ``stem`` then ``blocks`` (``channels`` wide each: GhostNetV2's bottlenecks,
    EfficientNet's and VanillaNet's stages) and returns the outputs of the blocks ``taps`` names, which
    ``Index`` rows then pick; one signature and one forward for every family.
    """

    @classmethod
    def from_row(cls, ch, args, n, scale):
        if ch[0] != 3:
            raise ValueError(f"{cls.__name__} takes the RGB image (use it as the first row)")
        m = cls(*args)
        return m, list(m.tap_channels)

    @property
    def tap_channels(self):
        return [self.channels[i] for i in self.taps]

    def forward(self, x):
        x, out = self.stem(x), []
        for i, block in enumerate(self.blocks):
            x = block(x)
            if i in self.taps:
                out.append(x)
        return out
