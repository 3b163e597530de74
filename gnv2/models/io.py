"""Weights files without pickle: tensors plus a JSON config, readable by ``torch.load(weights_only=True)``.

A gnv2 ``.pt`` is a dict: ``format``, ``version``, ``model_cfg`` (JSON string of the resolved model YAML),
``model_name``, ``names`` and ``model`` (a state dict). Training checkpoints add their own keys. A file in the
YOLOv8 reference's own format is read too, by ``reference_ckpt``'s restricted unpickler (which runs nothing),
as the gnv2 weights it converts to.
"""

import io
import json
import pickle
import re
import zipfile
from pathlib import Path

import torch

from gnv2.models.ckpt_checks import check_state, check_weights
from gnv2.models.ckpt_scan import scan_archive, unsafe_message
from gnv2.models.reference_ckpt import reference_model
from gnv2.utils.errors import CheckpointError, UserError
from gnv2.utils.fileio import atomic_write_bytes

FORMAT = "gnv2"


def weights_dict(model, half=True):
    """The model as a weights dict (FP16 floats when ``half``)."""
    state = {k: (v.detach().half() if half and v.is_floating_point() else v.detach()).cpu().clone()
             for k, v in model.state_dict().items()}
    from gnv2 import __version__

    return {
        "format": FORMAT,
        "version": __version__,
        "model_name": model.model_name,
        "model_cfg": json.dumps(model.yaml),
        "names": list(model.names),
        "model": state,
    }


def save_weights(model, path, half=True, extra=None):
    """Write ``model`` (and ``extra`` entries) atomically; returns the path."""
    ckpt = weights_dict(model, half=half)
    ckpt.update(extra or {})
    buf = io.BytesIO()
    torch.save(ckpt, buf)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)


def _unsafe_global(error) -> str:
    """The object torch refused to unpickle (``module.Name``), without its advice to load it unsafely."""
    found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", str(error))
    return found.group(1) if found else "an object that is not a tensor or a plain container"


def read_checkpoint(path):
    """Load a gnv2 weights/checkpoint dict, refusing anything that would need arbitrary unpickling.

    The contents are checked too (config, weights, names), so a file that loads but holds the wrong
    things is one CheckpointError line here, not a KeyError wherever it is first used. A file of the
    reference's classes (``ultralytics.*``) is read by the restricted unpickler instead and converted.
    """
    return _read(path)[0]


def _reference_weights(path):
    """A reference-format file as (the gnv2 weights dict it converts to, its tensors as stored; the model).
    The size its run trained at becomes ``config: {imgsz}``, as gnv2's runs record it (predict/export default)."""
    model, state, imgsz = reference_model(path)
    ckpt = weights_dict(model, half=False)
    ckpt.update(model=state, converted_from="reference")
    if imgsz is not None:
        ckpt["config"] = {"imgsz": imgsz}
    check_weights(ckpt, path)
    return ckpt, model


def _read(path):
    """(checkpoint dict, the model when reading it meant building one: a reference-format file; else None)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: weights file not found")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path}: weights file is empty")
    if scan_archive(path):  # the reference's format: read without running it
        return _reference_weights(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        raise CheckpointError(unsafe_message(path, _unsafe_global(e))) from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, ValueError, OSError) as e:
        raise CheckpointError(f"{path}: not a readable weights file (corrupt or truncated?): {str(e).splitlines()[0]}") from None
    check_weights(ckpt, path)
    return ckpt, None


def load_weights(path, key="model"):
    """(model in eval mode with FP32 weights, checkpoint dict) from a gnv2 (or reference-format) weights file."""
    from gnv2.models.zoo import model_from_config

    ckpt, built = _read(path)
    if built is not None and key == "model":
        return built.eval(), ckpt
    cfg = json.loads(ckpt["model_cfg"])
    try:
        model = model_from_config(cfg, names=ckpt.get("names"), model_name=ckpt.get("model_name"))
    except UserError as e:
        raise CheckpointError(f"{path}: its stored model config cannot be built: {e}") from None
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, RuntimeError) as e:  # a file's config
        raise CheckpointError(f"{path}: its stored model config cannot be built ({type(e).__name__}: {e})") from None
    state = ckpt[key]
    check_state(state, model.state_dict(), path, key)  # before a tensor is converted or copied
    state = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
    try:
        model.load_state_dict(state)
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit the stored model config: {str(e).splitlines()[0]}") from None
    return model.eval(), ckpt


def convert_weights(src, out):
    """Any weights file gnv2 reads (a reference-format one included) written as a gnv2 weights file.

    FP16 when the source is (as the reference stores), so no value changes. Returns (model, source dict)."""
    model, ckpt = load_weights(src)
    floats = [v for v in ckpt["model"].values() if v.is_floating_point()]
    half = bool(floats) and all(v.dtype == torch.float16 for v in floats)
    extra = {"converted_from": ckpt.get("converted_from", FORMAT)}
    if ckpt.get("converted_from") == "reference" and ckpt.get("config"):
        extra["config"] = ckpt["config"]  # the trained size (a run's config otherwise stays with its run)
    save_weights(model, out, half=half, extra=extra)
    return model, ckpt
