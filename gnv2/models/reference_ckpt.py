"""Reference-format checkpoints (the YOLOv8 reference's ``.pt``, a pickle of its own classes) read without
running anything they name, and matched to the gnv2 zoo model that holds the same tensors.

A normal unpickler would import and call whatever a file names. Here every class of the reference's and of
torch.nn's modules becomes an inert stand-in that only keeps the state the pickle hands it; tensors are
rebuilt from the archive's bytes by our own code, once their storages, views (``ckpt_archive``), fields
(``ckpt_checks``) and shapes (against the zoo model) are checked; containers are built by their own types; any other
callable (``builtins.exec``, ``os.system``, ...) is refused before it could be called. The module tree the
stand-ins then hold (``_modules`` / ``_parameters`` / ``_buffers``, as torch.nn.Module pickles itself) is the
state dict; gnv2's zoo models hold the same tensors under ``layers.`` where the reference has ``model.``.
"""

import io
import pickle
import re
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import torch

from gnv2.models.ckpt_archive import (UNREADABLE, Refusal, StandIn, StorageKind, TensorRef, TorchZip, materialise,
                                      rebuild_tensor)
from gnv2.models.ckpt_checks import MAX_MODULE_DEPTH, check_reference, module_state
from gnv2.models.parser import load_model_yaml, pick_scale
from gnv2.models.zoo import build_model, resolve
from gnv2.utils.errors import CheckpointError

# classes of these modules are what a reference file is made of: each becomes an inert stand-in
STAND_IN_MODULES = ("ultralytics.", "torch.nn.modules.")
# plain values that a reference file's saved arguments may hold: inert stand-ins as well
STAND_IN_GLOBALS = {
    ("pathlib", "Path"), ("pathlib", "PosixPath"), ("pathlib", "WindowsPath"), ("pathlib", "PurePosixPath"),
    ("pathlib", "PureWindowsPath"), ("types", "SimpleNamespace"), ("argparse", "Namespace"), ("torch", "device"),
    ("torch", "Tensor"), ("torch.nn.parameter", "Parameter"), ("numpy", "dtype"), ("numpy", "ndarray"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
}
# containers, built by their own types (they only store what they are given)
CONTAINERS = {("collections", "OrderedDict"): OrderedDict, ("builtins", "set"): set,
              ("builtins", "frozenset"): frozenset, ("torch", "Size"): torch.Size}
STORAGE_DTYPES = {
    "HalfStorage": torch.float16, "FloatStorage": torch.float32, "DoubleStorage": torch.float64,
    "BFloat16Storage": torch.bfloat16, "LongStorage": torch.int64, "IntStorage": torch.int32,
    "ShortStorage": torch.int16, "CharStorage": torch.int8, "ByteStorage": torch.uint8, "BoolStorage": torch.bool,
    "UntypedStorage": torch.uint8,
}
DTYPE_NAMES = ("float16", "float32", "float64", "bfloat16", "half", "float", "double", "int64", "int32", "int16",
               "int8", "uint8", "bool", "long", "int", "short")
# the zoo models a reference checkpoint may convert to (those the reference ships weights for)
CONVERTIBLE = ("yolov8n", "yolov8s", "yolov8m", "yolov8l", "yolov8x", "yolov5n", "yolov5s", "yolov5m", "yolov5l",
               "yolov5x", "yolov10n", "yolov10s")


def rebuild_parameter(data, *rest):
    """``torch._utils._rebuild_parameter(_with_state)``: the tensor itself is all a state dict needs."""
    if not isinstance(data, (torch.Tensor, TensorRef)):
        raise Refusal("a parameter that holds no tensor")
    return data


def rebuild_from_type(func, new_type, args, state=None):
    """``torch._tensor._rebuild_from_type_v2``: only with one of the rebuilders above."""
    if func not in (rebuild_tensor, rebuild_parameter):
        raise Refusal("a tensor subclass rebuilt by a function that is not a tensor rebuilder")
    return func(*args)


REBUILDERS = {("torch._utils", "_rebuild_tensor_v2"): rebuild_tensor, ("torch._utils", "_rebuild_tensor"): rebuild_tensor,
              ("torch._utils", "_rebuild_parameter"): rebuild_parameter,
              ("torch._utils", "_rebuild_parameter_with_state"): rebuild_parameter,
              ("torch._tensor", "_rebuild_from_type_v2"): rebuild_from_type}


def _target(obj, kind, opcode):
    """The object an opcode mutates, when it is a container of ``kind`` that this unpickler built."""
    if not isinstance(obj, kind):
        raise Refusal(f"its {opcode} acts on a {type(obj).__name__}, which only a {kind.__name__} may take")
    return obj


class ForeignGlobal(Refusal):
    """A global of the pickle that is none of the above: ``name`` is its ``module.name``."""

    def __init__(self, name, message):
        super().__init__(message)
        self.name = name


class RestrictedUnpickler(pickle._Unpickler):  # the Python unpickler: its opcodes can be narrowed one by one
    """Builds only stand-ins, containers, dtypes and tensors; every other global is refused by name, and the
    opcodes that mutate an object (BUILD, SETITEM(S), APPEND(S), ADDITEMS) only touch what they may."""

    dispatch = dict(pickle._Unpickler.dispatch)

    def __init__(self, data: bytes, archive: TorchZip):
        super().__init__(io.BytesIO(data), encoding="utf-8")
        self.archive = archive
        self.stand_ins, self.storages = {}, {}

    def load_build(self):
        state = self.stack.pop()
        inst = self.stack[-1]
        if isinstance(inst, StandIn):
            inst.__setstate__(state)
        elif not (isinstance(inst, OrderedDict) and isinstance(state, dict)):  # a state dict's _metadata: unused
            raise Refusal(f"it sets the state of a {type(inst).__name__}, which only the model's classes may have")

    def load_setitem(self):
        value, key = self.stack.pop(), self.stack.pop()
        _target(self.stack[-1], dict, "SETITEM")[key] = value

    def load_setitems(self):
        items = self.pop_mark()
        target = _target(self.stack[-1], dict, "SETITEMS")
        for i in range(0, len(items), 2):
            target[items[i]] = items[i + 1]

    def load_append(self):
        value = self.stack.pop()
        _target(self.stack[-1], list, "APPEND").append(value)

    def load_appends(self):
        items = self.pop_mark()
        _target(self.stack[-1], list, "APPENDS").extend(items)

    def load_additems(self):
        items = self.pop_mark()
        _target(self.stack[-1], set, "ADDITEMS").update(items)

    def find_class(self, module, name):
        module = "builtins" if module == "__builtin__" else module
        key = (module, name)
        if key in REBUILDERS:
            return REBUILDERS[key]
        if key in CONTAINERS:
            return CONTAINERS[key]
        if module == "torch" and name in STORAGE_DTYPES:
            return StorageKind(STORAGE_DTYPES[name])
        if module == "torch" and name in DTYPE_NAMES:
            return getattr(torch, name)
        if module.startswith(STAND_IN_MODULES) or key in STAND_IN_GLOBALS:
            if key not in self.stand_ins:
                self.stand_ins[key] = type(name, (StandIn,), {"__module__": module, "__qualname__": name})
            return self.stand_ins[key]
        raise ForeignGlobal(f"{module}.{name}", f"it names {module}.{name}, which unpickling would call (code, not "
                            "data); a reference checkpoint holds only tensors, containers and its model classes, and "
                            "gnv2 builds nothing else")

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage" and isinstance(pid[1], StorageKind)):
            raise Refusal(f"an unknown persistent id of {type(pid).__name__}")
        key = str(pid[2])
        if key not in self.storages:  # checked against its member now, read only once its shapes fit
            self.storages[key] = self.archive.storage(key, pid[1].dtype, pid[4])
        elif (self.storages[key].dtype, self.storages[key].numel) != (pid[1].dtype, pid[4]):
            raise Refusal(f"its storage {key!r:.40} is declared twice, as different types or sizes")
        return self.storages[key]


RestrictedUnpickler.dispatch.update({
    pickle.BUILD[0]: RestrictedUnpickler.load_build, pickle.SETITEM[0]: RestrictedUnpickler.load_setitem,
    pickle.SETITEMS[0]: RestrictedUnpickler.load_setitems, pickle.APPEND[0]: RestrictedUnpickler.load_append,
    pickle.APPENDS[0]: RestrictedUnpickler.load_appends, pickle.ADDITEMS[0]: RestrictedUnpickler.load_additems})


def load_reference_pickle(path):
    """The object a torch zip-format checkpoint holds, with the reference's classes as stand-ins and its
    tensors as checked TensorRefs (nothing read from the archive but the pickle)."""
    path = Path(path)
    with TorchZip(path) as archive:
        try:
            return RestrictedUnpickler(archive.pickle_bytes(), archive).load()
        except Refusal as e:
            raise CheckpointError(f"{path}: refused: {e}") from None
        except UNREADABLE as e:
            raise CheckpointError(f"{path}: not a readable reference checkpoint ({type(e).__name__}: "
                                  f"{str(e).splitlines()[0][:120] if str(e) else ''})") from None


@dataclass
class ReferenceModel:
    """What a reference checkpoint holds that gnv2 needs: tensors (under gnv2's names) and what they are."""

    state: dict  # gnv2 name -> tensor, as stored
    rows: tuple  # the class name of each row of the model (Conv, C2f, ..., Detect)
    nc: int
    names: list = None
    hint: str = None  # the model name the file's own config gives (e.g. yolov8s)
    imgsz: int = None  # the size its run trained at (train_args imgsz), when a valid one
    end2end: bool = None  # YOLOv10: its own decoding (one-to-one top-k, or one-to-many + NMS when False)


def module_tensors(obj, prefix="", out=None, depth=0):
    """The state dict (TensorRefs) of a stand-in module tree that ``check_reference`` passed, in
    ``nn.Module.state_dict`` order."""
    out = {} if out is None else out
    if depth > MAX_MODULE_DEPTH:
        raise Refusal(f"modules nested deeper than {MAX_MODULE_DEPTH} at {prefix!r}")
    state = module_state(obj, prefix.rstrip(".") or "the model")
    skipped = state.get("_non_persistent_buffers_set") or set()
    for kind in ("_parameters", "_buffers"):
        entries = state.get(kind) or {}
        if not isinstance(entries, dict):
            raise Refusal(f"{prefix}{kind} is a {type(entries).__name__}, not a dict")
        for name, tensor in entries.items():
            if tensor is None or (kind == "_buffers" and name in skipped):
                continue
            if not isinstance(tensor, TensorRef):
                raise Refusal(f"{prefix}{name} is a {type(tensor).__name__}, not a tensor")
            out[f"{prefix}{name}"] = tensor
    children = state.get("_modules") or {}
    if not isinstance(children, dict):
        raise Refusal(f"{prefix}_modules is a {type(children).__name__}, not a dict")
    for name, child in children.items():
        if child is not None:
            module_tensors(child, f"{prefix}{name}.", out, depth + 1)
    return out


def _hint(cfg):
    """yolov8s from the file's config (``yaml_file: yolov8s.yaml``; the reference's 'u' models: yolov5su)."""
    found = re.match(r"(yolov(?:5|8|10)[nsmlx])u?$", Path(str(cfg.get("yaml_file", ""))).stem)
    return found.group(1) if found else None


def _train_args(ckpt) -> dict:
    """The run's arguments a reference file saves (a dict, or a namespace's state); {} when none."""
    args = ckpt.get("train_args") if isinstance(ckpt, dict) else None
    state = args.pickle_state if isinstance(args, StandIn) else args
    return state if isinstance(state, dict) else {}


def _trained_size(value):
    """train_args imgsz as one size (the reference trains square at the larger of a pair); None unless an int
    or a pair of ints from 32 to 16384 (the stride is checked once the model is known)."""
    sizes = list(value) if isinstance(value, (list, tuple)) and len(value) == 2 else [value]
    if all(isinstance(v, int) and not isinstance(v, bool) and 32 <= v <= 16384 for v in sizes):
        return max(sizes)
    return None


def _end2end(path, args, cfg, head):
    """A YOLOv10 file's own decoding: train_args end2end, else its yaml's, else its head's; None when unsaid."""
    for where, source in (("train_args", args), ("the model's yaml", cfg), ("its head", head)):
        value = source.get("end2end")
        if value is not None and not isinstance(value, bool):
            raise CheckpointError(f"{path}: {where} end2end is {type(value).__name__} {value!r:.40}, expected true "
                                  "or false")
        if value is not None:
            return value
    return None


def read_reference(path) -> ReferenceModel:
    """The model a reference checkpoint holds (its EMA when it has one, as the reference itself loads)."""
    path = Path(path)
    ckpt = load_reference_pickle(path)
    model, attrs, nc, names = check_reference(ckpt, path)
    try:
        modules = module_state(attrs["_modules"]["model"], "model")["_modules"]
        rows = tuple(type(m).__name__ for m in modules.values())
        head = module_state(list(modules.values())[-1], "the head") if modules else {}
        tensors = module_tensors(model)
    except Refusal as e:
        raise CheckpointError(f"{path}: refused: {e}") from None
    state = {"layers." + k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    if not state:
        raise CheckpointError(f"{path}: its model has no tensors under 'model.'")
    args, cfg = _train_args(ckpt), attrs.get("yaml") or {}
    return ReferenceModel(state, rows, nc, names, _hint(cfg), _trained_size(args.get("imgsz")),
                          _end2end(path, args, cfg, head))


def _zoo_signature(name):
    """(row class names, first conv width) of a zoo model, from its YAML alone (nothing built)."""
    path, scale, _ = resolve(name)
    cfg, _ = load_model_yaml(path)
    rows = tuple(str(r[2]).split(".")[-1] for r in cfg["backbone"] + cfg["head"])
    return rows, pick_scale(cfg, scale, path)[1].channels(cfg["backbone"][0][3][0])


def match_zoo_model(ref: ReferenceModel, path="checkpoint"):
    """The gnv2 zoo model whose tensors are the file's, name for name and shape for shape, with its weights.

    Candidates come from the row classes and the stem width (read from the YAMLs), so one model is built."""
    first = ref.state.get("layers.0.conv.weight")
    width = first.shape[0] if first is not None else None
    candidates = sorted((n for n in CONVERTIBLE if _zoo_signature(n) == (ref.rows, width)), key=lambda n: n != ref.hint)
    closest = None
    for name in candidates:
        model = build_model(name, nc=ref.nc, names=ref.names)
        target = model.state_dict()
        fits = sum(k in ref.state and ref.state[k].shape == v.shape for k, v in target.items())
        if fits == len(target) == len(ref.state):  # shapes checked: now the bytes may be read
            ref.state = materialise(ref.state)
            model.load_state_dict(ref.state)
            return model
        closest = max(closest or (0, 0, ""), (fits, len(target), name))
    detail = (f"closest: {closest[2]}, {closest[0]} of {closest[1]} tensors fit" if closest else
              f"its rows ({', '.join(ref.rows[:4])}, ..., {ref.rows[-1] if ref.rows else '-'}) and stem width {width} "
              "are none of theirs")
    raise CheckpointError(f"{path}: its {len(ref.state)} tensors match no gnv2 zoo model that a reference checkpoint "
                          f"converts to ({', '.join(CONVERTIBLE)}): {detail}")


def reference_model(path):
    """(gnv2 model with the file's weights, the file's tensors under gnv2's names, as stored, the size its run
    trained at or None). A YOLOv10 file's end2end is its model's (``model.yaml`` keeps it for the gnv2 .pt)."""
    ref = read_reference(path)
    model = match_zoo_model(ref, path)
    if ref.end2end is not None and hasattr(model.head, "set_end2end"):
        model.head.set_end2end(ref.end2end)
        model.end2end = ref.end2end
        model.yaml["end2end"] = ref.end2end
    imgsz = ref.imgsz if ref.imgsz is not None and ref.imgsz % int(model.stride.max()) == 0 else None
    return model, ref.state, imgsz
