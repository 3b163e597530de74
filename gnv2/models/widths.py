"""Inner widths the YAML language cannot derive: what a pruned model's definition records.

A model YAML (and a ``.pt``'s ``model_cfg``) may carry ``widths: {module path: spec}``; the model is built
from its rows as usual, then each named module is rebuilt at the recorded width (its tensors come from the
weights file as ever). Specs, one per kind of module:

    {"conv": [in, out, groups]}   nn.Conv2d (kernel, stride, padding, dilation and bias kept)
    {"bn": n}                     nn.BatchNorm2d
    {"linear": [in, out]}         nn.Linear
    {"split": [a, b]}             a C2f's two halves of its first conv (straight on, into the blocks)

``gnv2.prune`` writes them (``changed_widths`` of the pruned model against a fresh build); train, val,
export, predict and ``profile`` read the ``.pt`` unchanged.
"""

from torch import nn

from gnv2.utils.errors import ConfigError


def module_widths(model):
    """{module path: spec} of every module whose width a pruner may change."""
    out = {}
    for name, m in model.named_modules():
        if isinstance(m, nn.Conv2d):
            out[name] = {"conv": [m.in_channels, m.out_channels, m.groups]}
        elif isinstance(m, nn.BatchNorm2d):
            out[name] = {"bn": m.num_features}
        elif isinstance(m, nn.Linear):
            out[name] = {"linear": [m.in_features, m.out_features]}
        elif getattr(m, "split", None) is not None and hasattr(m, "cv1"):
            out[name] = {"split": [int(c) for c in m.split]}
    return out


def changed_widths(model, fresh):
    """The specs of ``model`` that differ from ``fresh`` (the same definition built without ``widths``)."""
    before = module_widths(fresh)
    return {k: v for k, v in module_widths(model).items() if before.get(k) != v}


def _rebuilt(m, spec):
    if "conv" in spec and isinstance(m, nn.Conv2d):
        c_in, c_out, groups = spec["conv"]
        return nn.Conv2d(c_in, c_out, m.kernel_size, m.stride, m.padding, m.dilation, groups, m.bias is not None,
                         m.padding_mode)
    if "bn" in spec and isinstance(m, nn.BatchNorm2d):
        return nn.BatchNorm2d(spec["bn"], m.eps, m.momentum, m.affine, m.track_running_stats)
    if "linear" in spec and isinstance(m, nn.Linear):
        return nn.Linear(*spec["linear"], bias=m.bias is not None)
    return None


def apply_widths(model, widths, source="<config>"):
    """Rebuild the modules ``widths`` names at their recorded widths (in place); a bad entry is a ConfigError."""
    if not isinstance(widths, dict):
        raise ConfigError(f"{source}: 'widths' must be a mapping of module path -> width spec, got {widths!r}"[:300])
    for name, spec in widths.items():
        try:
            m = model.get_submodule(str(name))
        except AttributeError:
            raise ConfigError(f"{source}: widths: no module {name!r} in this model") from None
        if not isinstance(spec, dict) or len(spec) != 1:
            raise ConfigError(f"{source}: widths: {name}: expected one of conv/bn/linear/split, got {spec!r}"[:300])
        ((kind, value),) = spec.items()
        numbers = value if isinstance(value, list) else [value]
        if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in numbers):
            raise ConfigError(f"{source}: widths: {name}: {kind} widths must be whole numbers >= 1, got {value!r}")
        if kind == "split" and hasattr(m, "split"):
            m.split = list(value)
            continue
        new = _rebuilt(m, spec)
        if new is None:
            raise ConfigError(f"{source}: widths: {name} is a {type(m).__name__}, not a {kind} layer")
        parent, _, leaf = str(name).rpartition(".")
        setattr(model.get_submodule(parent) if parent else model, leaf, new)
    return model
