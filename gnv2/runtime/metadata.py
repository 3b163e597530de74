"""What a deployed file must carry so a runtime needs nothing else: class names, strides, input size,
model name, gnv2 version, whether the graph already ends in final detections, and the confidence to
deploy with (``conf``: the best-F1 confidence of the weights' validation, None when not known).

ONNX files keep it in ``metadata_props`` (one JSON value per key, so lists and booleans survive the
string-only field); a TensorRT engine has no such field, so it travels in a ``<engine>.json`` sidecar.
"""

import json
from pathlib import Path

from gnv2.runtime.onnxfile import load_onnx_proto
from gnv2.utils.errors import CheckpointError
from gnv2.utils.fileio import atomic_write_text

KEYS = ("model_name", "names", "nc", "stride", "imgsz", "batch", "dynamic", "end2end", "nms", "format",
        "gnv2_version", "task", "conf")


def build_metadata(model, imgsz, fmt, batch=1, dynamic=False, nms=None, conf=None):
    """The metadata dict of an export of ``model``; ``nms`` holds the in-graph NMS settings or None,
    ``conf`` the saved best-F1 confidence (``Detector``'s default threshold) or None."""
    from gnv2 import __version__

    size = [int(imgsz), int(imgsz)] if isinstance(imgsz, int) else [int(s) for s in imgsz]
    return {
        "model_name": str(model.model_name),
        "names": [str(n) for n in model.names],
        "nc": int(model.nc),
        "stride": [int(s) for s in model.stride.tolist()],
        "imgsz": size,
        "batch": int(batch),
        "dynamic": bool(dynamic),
        "end2end": bool(getattr(model, "end2end", False)),
        "nms": dict(nms) if nms else None,
        "format": str(fmt),
        "gnv2_version": __version__,
        "task": "detect",
        "conf": None if conf is None else float(conf),
    }


def set_onnx_metadata(onnx_model, meta):
    """Replace ``onnx_model``'s metadata_props with ``meta`` (JSON-encoded values); returns the model."""
    del onnx_model.metadata_props[:]
    for key, value in meta.items():
        prop = onnx_model.metadata_props.add()
        prop.key, prop.value = key, json.dumps(value)
    return onnx_model


def parse_props(props, source):
    """metadata_props (key -> JSON string) back into values; a file without gnv2 keys is refused."""
    meta = {}
    for key, value in props.items():
        try:
            meta[key] = json.loads(value)
        except (json.JSONDecodeError, TypeError):
            meta[key] = value
    missing = [k for k in ("names", "imgsz", "stride") if k not in meta]
    if missing:
        raise CheckpointError(f"{source}: not a gnv2 export (metadata lacks {', '.join(missing)}); "
                              f"re-export it with `gnv2 export`")
    return meta


def sidecar_path(engine_path):
    return Path(str(engine_path) + ".json")


def write_sidecar(engine_path, meta):
    atomic_write_text(sidecar_path(engine_path), json.dumps(meta, indent=2) + "\n")


def read_sidecar(engine_path):
    path = sidecar_path(engine_path)
    if not path.is_file():
        raise CheckpointError(f"{engine_path}: metadata file {path.name} is missing next to the engine")
    try:
        props = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{path}: line {e.lineno}: not valid JSON ({e.msg})") from None
    return parse_props({k: json.dumps(v) for k, v in props.items()}, path)


def read_metadata(path):
    """The metadata of an exported ``.onnx`` (from metadata_props) or ``.engine`` (from its sidecar)."""
    path = Path(path)
    if path.suffix == ".engine":
        return read_sidecar(path)
    proto = load_onnx_proto(path, load_weights=False)
    return parse_props({p.key: p.value for p in proto.metadata_props}, path)
