"""``freeze``: layers that keep the weights a run starts from, the reference's key for fine-tuning on few images.

``freeze: 10`` holds the first ten rows of the model definition (YOLOv8's backbone), ``freeze: [0, 1, 2]`` the
rows listed. Their parameters get no gradient and are left out of the optimizer; their BatchNorm statistics
still follow the new images (the layers stay in train mode, as the reference's do). The value is recorded in
args.yaml and the checkpoints, so a resumed run holds the same rows.
"""

from gnv2.utils.errors import ConfigError


def freeze_value(value, where="freeze"):
    """``freeze`` as written (an int, a list, '0,1,2' or '[0, 1, 2]' from a flag) -> None, a count or sorted rows."""
    if value is None:
        return None
    if isinstance(value, str):
        items = [t for t in value.strip().strip("[]").replace(",", " ").split() if t]
        value = items[0] if len(items) == 1 and not value.strip().startswith("[") else items
    if isinstance(value, (list, tuple)):
        rows = [_whole(v, where) for v in value]
        if not rows:
            raise ConfigError(f"{where}: an empty list freezes nothing; leave the key out (or 0)")
        return sorted(set(rows))
    return _whole(value, where)


def _whole(value, where):
    if isinstance(value, bool):
        raise ConfigError(f"{where}: {value!r} is not a layer count; give N (the first N layers) or a list of rows")
    try:
        number = int(value)
    except (TypeError, ValueError):
        number = None
    if number is None or number < 0 or str(number) != str(value).strip().removesuffix(".0"):
        raise ConfigError(f"{where}: {value!r} is not a layer count or a row index (a whole number >= 0)")
    return number


def frozen_rows(spec, model):
    """The row indices ``spec`` (a freeze_value) names in ``model``; refused when one is not a row or all are."""
    n_rows, name = len(model.layers), getattr(model, "model_name", None) or "the model"
    if spec is None or spec == 0:
        return []
    rows = list(range(spec)) if isinstance(spec, int) else list(spec)
    outside = [r for r in rows if r >= n_rows]
    if isinstance(spec, int) and outside:
        raise ConfigError(f"freeze {spec}: {name} has {n_rows} layers (rows 0-{n_rows - 1}); freezing them all "
                          f"would leave nothing to train")
    if outside:
        raise ConfigError(f"freeze: row {outside[0]} is not a layer of {name} (rows 0-{n_rows - 1})")
    if len(rows) == n_rows:
        raise ConfigError(f"freeze: rows {rows[0]}-{rows[-1]} are every layer of {name}; nothing would train")
    return rows


def freeze_layers(model, spec):
    """Turn off the gradients of the rows ``spec`` names; (rows, parameters frozen). Call before the
    optimizer is built (it takes only the parameters that need a gradient)."""
    rows = frozen_rows(spec, model)
    count = 0
    for row in rows:
        for p in model.layers[row].parameters():
            if p.requires_grad:
                count += p.numel()
            p.requires_grad_(False)
    return rows, count


def describe_freeze(rows, count):
    """'freeze: rows 0-9 (1,234,567 parameters) keep their starting weights' (None with nothing frozen)."""
    if not rows:
        return None
    ranges, start = [], rows[0]
    for prev, row in zip(rows, rows[1:] + [None]):
        if row != prev + 1:
            ranges.append(str(start) if start == prev else f"{start}-{prev}")
            start = row
    rows_text = f"row{'s' if len(rows) > 1 else ''} {', '.join(ranges)}"
    return f"freeze: {rows_text} ({count:,} parameters) keep their starting weights"
