"""Hostile checkpoints made from valid ones: zip members rewritten, pickles patched, structures replaced.

Shared by the table-driven tests (``test_hostile_checkpoints.py``) and the fuzz tests' child process
(``fuzz_checkpoints_child.py``). Every file starts as a valid yolov8n (gnv2 ``.pt``, the reference's
layout, or a resumable last.pt) and is changed in one way, so a refusal is of that change alone.
"""

import collections
import copy
import io
import pickletools
import struct
import sys
import warnings
import zipfile
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: reference_layout

from reference_layout import as_reference_module, reference_classes  # noqa: E402

from gnv2.models import build_model  # noqa: E402
from gnv2.models.io import save_weights  # noqa: E402
from gnv2.train.checkpoint import build_checkpoint  # noqa: E402
from gnv2.train.optim import build_optimizer, build_scheduler  # noqa: E402

NAMES = ["cow", "calf"]
HUGE = 2**28  # elements: 1 GiB of float32, 512 MiB of float16


def tiny_model():
    torch.manual_seed(0)
    return build_model("yolov8n", names=NAMES).eval()


class View:
    """Pickles as the tensor torch would rebuild from ``storage`` with any offset, sizes and strides."""

    def __init__(self, storage, offset, size, stride):
        self.args = (storage, offset, tuple(size), tuple(stride))

    def __reduce__(self):
        return torch._utils._rebuild_tensor_v2, (*self.args, False, collections.OrderedDict())


def storage_of(n, dtype=torch.float16):
    """A typed storage of ``n`` zeros (pickled as torch.HalfStorage & co., as tensors' storages are)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TypedStorage is deprecated, yet it is what checkpoints name
        return torch.zeros(n, dtype=dtype).storage()


def write_gnv2(model, path):
    """``model`` as a gnv2 .pt (FP16, as gnv2 writes weights)."""
    return save_weights(model, path)


def write_changed(ckpt: dict, path, change):
    """A copy of checkpoint dict ``ckpt`` changed by ``change(copy)``, saved as torch saves it."""
    ckpt = copy.deepcopy(ckpt)
    change(ckpt)
    deep_save(ckpt, path)
    return Path(path)


def deep_save(obj, path):
    """torch.save, with room for a 5,000-deep list (pickling recurses)."""
    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(50_000)
    try:
        torch.save(obj, path)
    finally:
        sys.setrecursionlimit(limit)


def write_reference(model, path, change=None, extra=None):
    """``model`` in the reference's layout; ``change(ref_module)`` edits the module tree before pickling."""
    with reference_classes() as named:
        ref = as_reference_module(model, named)
        if change is not None:
            change(ref)
        ckpt = {"date": "2024-01-01T00:00:00", "version": "8.1.0", "epoch": -1, "model": ref, "ema": None,
                "optimizer": None, "train_args": {"imgsz": 640, "epochs": 100}, **(extra or {})}
        deep_save(ckpt, path)
    return Path(path)


def resume_dict(model, epochs=3):
    """A resumable last.pt's dict of ``model`` after one epoch (no training run needed)."""
    optimizer = build_optimizer(model)
    scheduler = build_scheduler(optimizer, epochs, 0.01)
    ckpt = build_checkpoint(model, model=model, optimizer=optimizer, scheduler=scheduler, epoch=1, iteration=0,
                            config={"model": "yolov8n", "data": "data.yaml", "epochs": epochs, "imgsz": 64,
                                    "optimizer": "SGD"})
    ckpt.update(opt_steps=2, partial={"loss_sum": torch.ones(3), "count": 2, "elapsed": 1.5},
                early_stop={"best_epoch": 0, "stopped_at": None})
    return ckpt


# ---------------------------------------------------------------- the zip and the pickle as bytes
def members(path):
    with zipfile.ZipFile(path) as z:
        return [(i.filename, z.read(i.filename)) for i in z.infolist()]


def pickle_name(path):
    return next(n for n, _ in members(path) if n.endswith("/data.pkl"))


def largest_storage(path):
    """(member name, key) of the biggest tensor storage."""
    name, _ = max(((n, d) for n, d in members(path) if "/data/" in n), key=lambda m: len(m[1]))
    return name, name.rsplit("/", 1)[1]


def rezip(src, dst, replace=None, deflate=(), streams=None):
    """``src``'s members copied to ``dst`` in order: ``replace`` {name: bytes}, ``deflate`` names compressed,
    ``streams`` {name: (chunk, count)} written as ``count`` chunks (a member larger than memory allows)."""
    replace, streams = replace or {}, streams or {}
    with zipfile.ZipFile(dst, "w") as out:
        for name, data in members(src):
            info = zipfile.ZipInfo(name, date_time=(2024, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED if name in deflate or name in streams else zipfile.ZIP_STORED
            if name in streams:
                chunk, count = streams[name]
                with out.open(info, "w", force_zip64=True) as f:
                    for _ in range(count):
                        f.write(chunk)
            else:
                out.writestr(info, replace.get(name, data), compresslevel=1)
    return Path(dst)


def patch_numel(pkl: bytes, key: str, numel: int) -> bytes:
    """The pickle with storage ``key``'s declared element count (the int before the persistent id's
    closing TUPLE: ``('storage', kind, key, 'cpu', numel)``) set to ``numel``."""
    ops = list(pickletools.genops(pkl))
    for i, (op, arg, _) in enumerate(ops):
        if op.name == "BINUNICODE" and arg == str(key):
            end = next((j for j in range(i + 1, min(i + 6, len(ops))) if ops[j][0].name == "TUPLE"), None)
            if end is not None and "BINPERSID" in (ops[end + 1][0].name, ops[end + 2][0].name):
                return pkl[:ops[end - 1][2]] + b"\x8a" + _long(numel) + pkl[ops[end][2]:]
    raise ValueError(f"storage {key} not in the pickle")


def _long(n):
    raw = n.to_bytes((n.bit_length() + 8) // 8 or 1, "little", signed=True)
    return bytes([len(raw)]) + raw


def claim_size(path, name, size):
    """The zip's central directory entry of ``name`` made to claim ``size`` bytes (compressed and not)."""
    data = bytearray(Path(path).read_bytes())
    encoded = name.encode()
    at = data.find(b"PK\x01\x02")
    while at >= 0:
        length = struct.unpack_from("<H", data, at + 28)[0]
        if bytes(data[at + 46:at + 46 + length]) == encoded:
            struct.pack_into("<II", data, at + 20, size, size)
            Path(path).write_bytes(bytes(data))
            return Path(path)
        at = data.find(b"PK\x01\x02", at + 4)
    raise ValueError(f"{name} not in the central directory")


def repickle(src, dst, pkl):
    """``src`` with its data.pkl replaced by ``pkl`` (members stored, as torch writes them)."""
    return rezip(src, dst, replace={pickle_name(src): pkl})


def pickle_bytes(path):
    return dict(members(path))[pickle_name(path)]


def as_bytes(obj):
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()
