"""Checkpoints in the YOLOv8 reference's on-disk layout, made from gnv2 models without the reference.

The reference saves ``torch.save({"model": DetectionModel (FP16), "ema": None, "train_args": {...}, ...})``:
a pickle whose globals are its own classes (``ultralytics.nn.tasks.DetectionModel``,
``ultralytics.nn.modules.conv.Conv``, ...) and torch.nn's, each module pickled as torch.nn.Module pickles
itself (its ``__dict__``: ``_parameters``, ``_buffers``, ``_modules`` ...). Here a copy of a gnv2 model gets
classes of those names (in stand-in modules put into ``sys.modules`` only while pickling), its ``layers``
child becomes the reference's ``model`` Sequential, and the result is written with real pickling.
"""

import collections
import contextlib
import copy
import pickletools
import sys
import types
import zipfile

import torch
from torch import nn

REFERENCE_MODULES = {"DetectionModel": "ultralytics.nn.tasks", "Conv": "ultralytics.nn.modules.conv",
                     "Concat": "ultralytics.nn.modules.conv", "Detect": "ultralytics.nn.modules.head",
                     "v10Detect": "ultralytics.nn.modules.head"}  # every other gnv2 class: .block


@contextlib.contextmanager
def reference_classes():
    """A factory of classes named like the reference's, importable (for pickling) only inside the block."""
    made, saved = {}, {}

    def named(name):
        module = REFERENCE_MODULES.get(name, "ultralytics.nn.modules.block")
        if (module, name) not in made:
            parts = module.split(".")
            for i in range(1, len(parts) + 1):
                dotted = ".".join(parts[:i])
                if dotted not in saved:
                    saved[dotted] = sys.modules.get(dotted)
                    sys.modules[dotted] = types.ModuleType(dotted)
            cls = type(name, (nn.Module,), {"__module__": module, "__qualname__": name})
            setattr(sys.modules[module], name, cls)
            made[(module, name)] = cls
        return made[(module, name)]

    try:
        yield named
    finally:
        for dotted, module in saved.items():
            if module is None:
                sys.modules.pop(dotted, None)
            else:
                sys.modules[dotted] = module


def as_reference_module(model, named):
    """A copy of a gnv2 DetectionModel whose objects are of the reference's classes, under its names."""
    ref = copy.deepcopy(model).half()
    for m in ref.modules():
        if type(m).__module__.startswith("gnv2."):  # torch.nn's class where the reference uses it (Upsample)
            name = type(m).__name__
            m.__class__ = getattr(nn, name) if isinstance(getattr(nn, name, None), type) else named(name)
    layers = ref._modules.pop("layers")
    layers.__class__ = nn.Sequential
    ref._modules["model"] = layers
    ref.__dict__.update(names=dict(enumerate(model.names)), yaml=dict(model.yaml, yaml_file=f"{model.model_name}.yaml"))
    for key in ("model_name", "head"):
        ref.__dict__.pop(key, None)
    return ref


def write_reference_checkpoint(model, path, extra=None):
    """``model`` (a gnv2 DetectionModel) saved as the reference saves its weights; ``extra`` entries are
    pickled after the model (a payload a crafted file would carry, say). Returns the path."""
    with reference_classes() as named:
        ckpt = {"date": "2024-01-01T00:00:00", "version": "8.1.0", "license": "AGPL-3.0", "epoch": -1,
                "best_fitness": None, "model": as_reference_module(model, named), "ema": None, "updates": None,
                "optimizer": None, "train_args": {"imgsz": 640, "epochs": 100}, **(extra or {})}
        torch.save(ckpt, path)
    return path


def pickle_globals(path) -> set:
    """'module name' of every global the checkpoint's pickle names (GLOBAL and STACK_GLOBAL opcodes)."""
    with zipfile.ZipFile(path) as archive:
        data = archive.read(next(n for n in archive.namelist() if n.endswith("/data.pkl")))
    found, strings = set(), collections.deque(maxlen=2)
    for op, arg, _ in pickletools.genops(data):
        if op.name == "GLOBAL":
            found.add(arg)
        elif op.name == "STACK_GLOBAL":
            found.add(" ".join(strings))
        elif isinstance(arg, str):
            strings.append(arg)
    return found
