"""`train --weights W`: start a model from another model's tensors, wherever name and shape agree.

Fine-tuning from COCO weights is how most detectors start, and the weights at hand are rarely of the
very model being trained: YOLOv8s's neck and head are GNV2's, behind a different backbone. Rows are
paired section by section (the backbone from its first row, the head from its first row, so a backbone
of another length does not shift the neck's names), a row only with a row of the same module; inside a
pair every tensor whose name and shape match is copied. For the same model that is every tensor. A new
class count leaves the head's class outputs from scratch: the logit convs, and the whole class branch
where its hidden width follows the count (YOLOv8's max(c, min(nc, 100))).

`train --model X.pt` with X of other classes than the data's (the reference user's `model=yolov8s.pt`)
is that case: X's own architecture is built for the data's classes and X is transferred into it.
"""

import copy
import json
import re
from pathlib import Path

from torch import nn
from tqdm import tqdm

from gnv2.models.io import read_checkpoint
from gnv2.models.zoo import model_from_config
from gnv2.runtime.loader import load_model
from gnv2.utils.errors import CheckpointError, ConfigError
from gnv2.utils.fileio import atomic_write_text

_ROW_KEY = re.compile(r"^layers\.(\d+)\.(.+)$")


def _rows(cfg):
    """(section, position in section, module name) of every row of a resolved model config."""
    return [(section, j, str(row[2])) for section in ("backbone", "head") for j, row in enumerate(cfg.get(section) or [])]


def row_pairs(target_cfg, source_cfg) -> dict:
    """Target row index -> source row index: same section, same position in it, same module."""
    source = {(section, j): (i, module) for i, (section, j, module) in enumerate(_rows(source_cfg))}
    pairs = {}
    for i, (section, j, module) in enumerate(_rows(target_cfg)):
        match = source.get((section, j))
        if match and match[1] == module:
            pairs[i] = match[0]
    return pairs


def _source_key(key, pairs):
    found = _ROW_KEY.match(key)
    if not found:
        return key
    row = int(found.group(1))
    return f"layers.{pairs[row]}.{found.group(2)}" if row in pairs else None


def transfer_weights(model, path) -> dict:
    """Copy into ``model`` the tensors of weights file ``path`` (gnv2 or reference format) that fit.

    Returns what happened: counts, and the rows left from scratch or only in part (JSON-ready)."""
    try:
        ckpt = read_checkpoint(path)
    except CheckpointError as e:
        raise CheckpointError(f"--weights: {e}") from None
    source, target = ckpt["model"], model.state_dict()
    pairs = row_pairs(model.yaml, json.loads(ckpt["model_cfg"]))
    copied = {}
    for key, tensor in target.items():
        value = source.get(_source_key(key, pairs))
        if value is not None and value.shape == tensor.shape and value.is_floating_point() == tensor.is_floating_point():
            copied[key] = value
    model.load_state_dict(copied, strict=False)
    per_row = {}
    for key in target:
        found = _ROW_KEY.match(key)
        row = int(found.group(1)) if found else -1
        done, total = per_row.get(row, (0, 0))
        per_row[row] = (done + (key in copied), total + 1)
    return {
        "weights": str(path), "source_model": ckpt.get("model_name"), "transferred": len(copied), "tensors": len(target),
        "source_nc": json.loads(ckpt["model_cfg"]).get("nc"), "nc": model.nc,
        "rows_from_scratch": sorted(r for r, (done, _) in per_row.items() if done == 0),
        "rows_in_part": sorted(r for r, (done, total) in per_row.items() if 0 < done < total),
    }


def describe(report) -> str:
    """The log line: 'transferred N of M tensors, K layers from scratch' and which."""
    scratch, part = report["rows_from_scratch"], report["rows_in_part"]
    line = (f"weights {report['weights']} ({report['source_model']}): transferred {report['transferred']} of "
            f"{report['tensors']} tensors, {len(scratch)} layers from scratch")
    if scratch:
        line += f" ({_rows_text(scratch)})"
    if part:
        line += f", {len(part)} in part ({_rows_text(part)})"
    if report.get("source_nc") not in (None, report.get("nc")):
        line += f"; class outputs new: {report['nc']} classes, the file has {report['source_nc']}"
    return line


def _rows_text(rows):
    return ("row " if len(rows) == 1 else "rows ") + ", ".join(map(str, rows))


def _is_checkpoint(spec) -> bool:
    return not isinstance(spec, nn.Module) and Path(str(spec)).suffix.lower() == ".pt"


def starts_trained(spec, weights) -> bool:
    """Whether ``train`` starts ``spec`` from trained tensors: a module, a ``.pt``, or weights to transfer."""
    return bool(weights) or isinstance(spec, nn.Module) or _is_checkpoint(spec)


def start_model(spec, names, weights=None):
    """(the model ``train`` starts from, the weights file to transfer into it or None).

    ``spec`` as load_model takes it. A ``.pt`` whose class count is not the data's is not refused but
    fine-tuned: its own architecture built for ``names``, the file itself the weights to transfer (every
    tensor but the class outputs). Anything else is load_model's, with ``weights`` as given."""
    if isinstance(spec, nn.Module) or not _is_checkpoint(spec):
        return load_model(spec, names=names).model, weights
    own = load_model(spec).model  # read, checked and built with its own classes
    if own.nc == len(names):
        return load_model(own, names=names).model, weights
    if weights:
        raise ConfigError(f"--model {spec} has {own.nc} classes but the data has {len(names)}: training starts "
                          f"from its own tensors (class outputs rebuilt), which --weights {weights} would overwrite; "
                          f"give --model {spec} alone, or --model {own.model_name} --weights {weights}")
    cfg = dict(copy.deepcopy(own.yaml), nc=len(names))
    return model_from_config(cfg, names=list(names), model_name=own.model_name), str(spec)


def transfer_into(model, path, run) -> dict:
    """The trainer's step: transfer, then (rank 0) print the line and keep the report as transfer.json."""
    report = transfer_weights(model, path)
    if run.enabled:
        tqdm.write(describe(report))
        atomic_write_text(run.dir / "transfer.json", json.dumps(report, indent=1) + "\n")
    return report
