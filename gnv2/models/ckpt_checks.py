"""One validator per weights format: every field gnv2 reads from a file, checked for type and range once.

An unpickled file is only data of the types the pickle chose; code downstream expects a dict here, an int
there. ``check_weights`` (a gnv2 ``.pt``) and ``check_reference`` (a reference checkpoint's stand-ins)
say in one CheckpointError line which field is what instead, before anything uses it; ``check_state``
holds a state dict to the model it is for, shape by shape, before a tensor is copied or converted.
Messages describe a value by its type and length, never by its repr (a list nested 5,000 deep has none).
"""

import json
import math

import torch

from gnv2.models.ckpt_archive import Refusal, StandIn, TensorRef
from gnv2.utils.errors import CheckpointError

MAX_CLASSES = 10_000
MAX_CFG_CHARS = 1 << 20  # the JSON of a model YAML is a few KiB
MAX_CFG_DEPTH = 16
MAX_CFG_NUMBER = 65536  # widths, repeats, kernel sizes: the zoo's largest is 1024
MAX_MODULE_DEPTH = 64  # module nesting; a deeper tree is not a model


def kind(value) -> str:
    """'a list of 3', 'an int', ...: a value described without printing it."""
    name = type(value).__name__
    article = "an" if name[:1] in "aeiouAEIOU" else "a"
    return f"{article} {name} of {len(value)}" if isinstance(value, (list, tuple, dict, set)) else f"{article} {name}"


def is_int(value, low=None, high=None) -> bool:
    return (isinstance(value, int) and not isinstance(value, bool) and (low is None or value >= low)
            and (high is None or value <= high))


def is_number(value, low=-math.inf, high=math.inf) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and low <= value <= high


def within(value, depth_limit, number_limit=math.inf) -> bool:
    """Whether containers nest at most ``depth_limit`` deep and every number is at most ``number_limit`` in
    size (walked without recursion)."""
    stack = [(value, 0)]
    while stack:
        obj, depth = stack.pop()
        if isinstance(obj, (list, tuple, dict)):
            if depth >= depth_limit:
                return False
            stack.extend((v, depth + 1) for v in (obj.values() if isinstance(obj, dict) else obj))
        elif is_number(obj) and not abs(obj) <= number_limit:
            return False
    return True


def class_names(value, nc, where):
    """The names as a list of ``nc`` str, from a list or a dict {0..nc-1: name}; None when absent."""
    if value is None:
        return None
    if isinstance(value, dict):
        keys = list(value)
        if not all(is_int(k) for k in keys):
            raise Refusal(f"{where} has keys of types {sorted({type(k).__name__ for k in keys})}; expected class "
                          "indices (int)")
        if sorted(keys) != list(range(nc)):
            raise Refusal(f"{where} has {len(keys)} keys that are not 0..{nc - 1} (gaps or extra indices)")
        value = [value[k] for k in range(nc)]
    if not isinstance(value, (list, tuple)) or len(value) != nc or not all(isinstance(n, str) for n in value):
        raise Refusal(f"{where} is {kind(value)}, expected {nc} class names (str)")
    return list(value)


def _model_cfg(text):
    if not isinstance(text, str):
        raise Refusal(f"model_cfg is {kind(text)}, not the JSON of a model YAML with nc; it was not written by gnv2")
    if len(text) > MAX_CFG_CHARS:
        raise Refusal(f"model_cfg is {len(text)} characters, more than a model YAML's JSON ({MAX_CFG_CHARS})")
    try:
        cfg = json.loads(text)
    except json.JSONDecodeError as e:
        raise Refusal(f"its model_cfg is not valid JSON ({e.msg}, char {e.pos}); the file is damaged or was not "
                      "written by gnv2") from None
    except RecursionError:
        raise Refusal("its model_cfg nests deeper than a model YAML does") from None
    if not isinstance(cfg, dict) or not is_int(cfg.get("nc"), 1, MAX_CLASSES):
        raise Refusal(f"lacks a model config (model_cfg: the JSON of the model YAML with nc from 1 to {MAX_CLASSES}); "
                      "it was not written by gnv2")
    if not within(cfg, MAX_CFG_DEPTH, MAX_CFG_NUMBER):
        raise Refusal(f"its model_cfg nests deeper than {MAX_CFG_DEPTH} levels or holds a number beyond "
                      f"{MAX_CFG_NUMBER} (or NaN); a model YAML does not")
    for section in ("backbone", "head"):
        rows = cfg.get(section)
        if not isinstance(rows, list) or not all(isinstance(r, list) and len(r) == 4 and isinstance(r[2], str)
                                                 for r in rows):
            raise Refusal(f"model_cfg {section} is {kind(rows)}, expected rows [from, repeats, module, args]")
    if cfg.get("scale") is not None and not isinstance(cfg["scale"], str):
        raise Refusal(f"model_cfg scale is {kind(cfg['scale'])}, expected a str")
    if cfg.get("end2end") is not None and not isinstance(cfg["end2end"], bool):
        raise Refusal(f"model_cfg end2end is {kind(cfg['end2end'])}, expected true or false (a YOLOv10's decoding)")
    return cfg


OPTIONAL_FIELDS = {  # field -> (check, what it must be): what weights readers take from a gnv2 .pt
    "model_name": (lambda v: isinstance(v, str) and len(v) < 256, "a model name (str)"),
    "config": (lambda v: isinstance(v, dict), "a dict (the run's config)"),
    "conf": (lambda v: is_number(v, 0.0, 1.0), "a confidence from 0 to 1"),
    "epoch": (lambda v: is_int(v, -1), "an int"),
    "converted_from": (lambda v: isinstance(v, str), "a str"),
    "finished": (lambda v: isinstance(v, bool), "true or false"),
    "metrics": (lambda v: isinstance(v, dict), "a dict"),
}


def check_weights(ckpt, path) -> dict:
    """A gnv2 weights dict's fields; returns its model config. ``names`` given as a dict becomes a list."""
    if not isinstance(ckpt, dict) or ckpt.get("format") != "gnv2" or "model" not in ckpt:
        raise CheckpointError(f"{path}: not a gnv2 weights file (expected a dict with format='gnv2')")
    try:
        cfg = _model_cfg(ckpt.get("model_cfg"))
        state = ckpt["model"]
        if not isinstance(state, dict) or not state or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                                               for k, v in state.items()):
            raise Refusal(f"'model' is {kind(state)}, not a state dict of tensors; the file was not written by gnv2")
        ckpt["names"] = class_names(ckpt.get("names"), cfg["nc"], "'names'")
        for field, (ok, what) in OPTIONAL_FIELDS.items():
            if ckpt.get(field) is not None and not ok(ckpt[field]):
                raise Refusal(f"'{field}' is {kind(ckpt[field])}, expected {what}")
        imgsz = (ckpt.get("config") or {}).get("imgsz")
        if imgsz is not None and not is_int(imgsz, 32, 16384):
            raise Refusal(f"config imgsz is {kind(imgsz)}{f' {imgsz}' if is_int(imgsz) else ''}, expected an image "
                          "size from 32 to 16384")
    except Refusal as e:
        raise CheckpointError(f"{path}: {e}") from None
    return cfg


def check_state(state, target: dict, path, key="model"):
    """``state`` holds ``target``'s names at its shapes, nothing else: checked before a tensor is copied."""
    if not isinstance(state, dict) or not all(isinstance(v, (torch.Tensor, TensorRef)) for v in state.values()):
        raise CheckpointError(f"{path}: '{key}' is {kind(state)}, not a state dict of tensors")
    missing = [k for k in target if k not in state]
    extra = [k for k in state if k not in target]
    if missing or extra:
        raise CheckpointError(f"{path}: '{key}' does not fit the model its config builds: {len(missing)} tensors "
                              f"missing ({', '.join(map(str, missing[:3]))}), {len(extra)} unexpected "
                              f"({', '.join(map(str, extra[:3]))})")
    for name, tensor in target.items():
        if tuple(state[name].shape) != tuple(tensor.shape):
            raise CheckpointError(f"{path}: '{key}' tensor {name} has shape {tuple(state[name].shape)}, but the model "
                                  f"its config builds has {tuple(tensor.shape)}")


def module_state(obj, where):
    """The ``__dict__`` a stand-in module was pickled with (torch.nn.Module pickles its ``__dict__``)."""
    state = obj.pickle_state if isinstance(obj, StandIn) else None
    state = state[0] if isinstance(state, tuple) and len(state) == 2 else state  # (dict, slots)
    if not isinstance(state, dict):
        raise Refusal(f"{where} is {kind(obj)}, not a module")
    return state


MODULE_TABLES = (("_parameters", TensorRef), ("_buffers", TensorRef), ("_modules", StandIn))


def _check_module(state, where):
    for field, entry_type in MODULE_TABLES:
        table = state.get(field)
        if table is None:
            continue
        if not isinstance(table, dict):
            raise Refusal(f"{where} {field} is {kind(table)}, not a dict")
        for name, value in table.items():
            if not isinstance(name, str):
                raise Refusal(f"{where} {field} has a key that is {kind(name)}, not a name")
            if value is not None and not isinstance(value, entry_type):
                raise Refusal(f"{where} {field} {name!r:.40} is {kind(value)}, not a "
                              f"{'tensor' if entry_type is TensorRef else 'module'}")
    skipped = state.get("_non_persistent_buffers_set")
    if skipped is not None and not (isinstance(skipped, (set, frozenset)) and all(isinstance(n, str) for n in skipped)):
        raise Refusal(f"{where} _non_persistent_buffers_set is {kind(skipped)}, not a set of buffer names")


def _check_module_tree(root):
    stack = [(root, "the model", 0)]
    while stack:
        obj, where, depth = stack.pop()
        if depth > MAX_MODULE_DEPTH:
            raise Refusal(f"modules nested deeper than {MAX_MODULE_DEPTH} at {where}")
        state = module_state(obj, where)
        _check_module(state, where)
        prefix = "" if depth == 0 else f"{where}."
        stack.extend((child, f"{prefix}{name}", depth + 1) for name, child in (state.get("_modules") or {}).items()
                     if child is not None)


def check_reference(ckpt, path):
    """A reference checkpoint's stand-ins: (model module, its attributes, class count, names or None)."""
    model = ckpt if isinstance(ckpt, StandIn) else None
    try:
        if isinstance(ckpt, dict):
            model = ckpt.get("ema") if isinstance(ckpt.get("ema"), StandIn) else ckpt.get("model")
            args = ckpt.get("train_args")
            if args is not None and not isinstance(args, (dict, StandIn)):
                raise Refusal(f"train_args is {kind(args)}, not a dict")
        if not isinstance(model, StandIn):
            raise CheckpointError(f"{path}: holds no model (expected a dict with 'model' or 'ema', as the reference "
                                  "saves)")
        _check_module_tree(model)
        attrs = module_state(model, "the model")
        layers = (attrs.get("_modules") or {}).get("model")
        if not isinstance(layers, StandIn) or not isinstance(module_state(layers, "model").get("_modules"), dict):
            raise Refusal("the model has no 'model' module table (the reference's Sequential of rows)")
        cfg = attrs.get("yaml")
        if cfg is not None and not isinstance(cfg, dict):
            raise Refusal(f"the model's yaml is {kind(cfg)}, not a dict")
        nc = (cfg or {}).get("nc", attrs.get("nc"))
        if not is_int(nc, 1, MAX_CLASSES):
            raise CheckpointError(f"{path}: its model has no class count (yaml nc from 1 to {MAX_CLASSES}; it is "
                                  f"{kind(nc)})")
        if cfg is not None and cfg.get("yaml_file") is not None and not isinstance(cfg["yaml_file"], str):
            raise Refusal(f"the model's yaml_file is {kind(cfg['yaml_file'])}, not a str")
        return model, attrs, nc, class_names(attrs.get("names"), nc, "the model's names")
    except Refusal as e:
        raise CheckpointError(f"{path}: refused: {e}") from None
