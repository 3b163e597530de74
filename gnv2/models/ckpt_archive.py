"""The bytes of a torch zip checkpoint, checked before anything is allocated from them.

A checkpoint is a zip whose ``data.pkl`` names storages (``data/<key>``, a dtype and an element count)
and views of them (offset, sizes, strides). Two lies cost memory: a member that inflates to far more
than the file holds, and a view that reaches past its storage or overlaps itself (a stride-0 view of
2^28 elements over one float). So every member must be stored as torch writes it (not compressed,
sizes that agree, none claiming bytes the file does not have), every storage exactly the bytes its
pickle declares, and every view inside its storage and free of overlap. The tensors of a reference
file are only :class:`TensorRef` (what would be read) until their shapes are checked; ``materialise``
then reads each member with a read bounded by its checked size.
"""

import pickle
import struct
import zipfile
from dataclasses import dataclass
from pathlib import Path

import torch

from gnv2.utils.errors import CheckpointError

MAX_PICKLE_BYTES = 64 << 20  # a gnv2 resume checkpoint's data.pkl is well under 1 MiB
MAX_DIMS = 16
# what a damaged pickle raises in the Python unpickler (a truncated opcode argument is a struct.error)
UNREADABLE = (pickle.UnpicklingError, struct.error, EOFError, AttributeError, TypeError, ValueError, KeyError,
              IndexError, RuntimeError, RecursionError, OverflowError, MemoryError, UnicodeDecodeError)


class Refusal(Exception):
    """Something in the pickle that gnv2 will not build (the message says what)."""


class StandIn:
    """An object of a class the file names: it keeps the arguments and the state the pickle gives it and
    has no behaviour of its own, so building one runs nothing."""

    def __new__(cls, *args, **kwargs):
        obj = object.__new__(cls)
        obj.__dict__.update(pickle_args=args, pickle_state=None)
        return obj

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        self.__dict__["pickle_state"] = state


@dataclass(frozen=True)
class StorageKind:
    """What ``torch.HalfStorage`` & co. stand for in a file: the element type of a storage's bytes."""

    dtype: torch.dtype


@dataclass(frozen=True)
class Storage:
    """A storage's elements already in memory, as one flat tensor."""

    flat: torch.Tensor

    @property
    def numel(self):
        return self.flat.numel()


@dataclass(frozen=True)
class ArchiveStorage:
    """A storage still in the archive: member ``name`` of ``path``, ``numel`` elements of ``dtype``."""

    path: Path
    name: str
    dtype: torch.dtype
    numel: int

    @property
    def nbytes(self):
        return self.numel * _itemsize(self.dtype)


@dataclass(frozen=True)
class TensorRef:
    """A checked view of a storage, not yet read: what a state-dict entry of the file would be."""

    storage: object  # Storage | ArchiveStorage
    offset: int
    size: tuple
    stride: tuple

    @property
    def shape(self):
        return torch.Size(self.size)

    @property
    def dtype(self):
        return self.storage.flat.dtype if isinstance(self.storage, Storage) else self.storage.dtype

    def is_floating_point(self):
        return self.dtype.is_floating_point

    def numel(self):
        return self.shape.numel()


def _itemsize(dtype):
    return torch.empty(0, dtype=dtype).element_size()


def _is_count(v):
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def check_view(storage_numel, offset, size, stride):
    """Refuse a view that reaches past its storage or overlaps itself (stride 0 over many elements)."""
    if (len(size) != len(stride) or len(size) > MAX_DIMS or not all(map(_is_count, (offset, *size, *stride)))):
        raise Refusal(f"a tensor with offset {offset!r:.20}, size {size!r:.60}, stride {stride!r:.60}")
    if 0 in size:
        if offset > storage_numel:
            raise Refusal(f"an empty tensor at offset {offset} past its storage ({storage_numel} elements)")
        return
    last = offset + sum((n - 1) * s for n, s in zip(size, stride))
    if last >= storage_numel:
        raise Refusal(f"a tensor of size {size} (stride {stride}, offset {offset}) reaching past its storage "
                      f"({storage_numel} elements)")
    reached = 1  # elements spanned by the dims of smaller stride: a larger stride must step past them all
    for n, s in sorted(((n, s) for n, s in zip(size, stride) if n > 1), key=lambda d: d[1]):
        if s < reached:
            raise Refusal(f"a tensor of size {size} with stride {stride} that overlaps itself (it would expand "
                          f"{storage_numel} stored elements to {torch.Size(size).numel()})")
        reached += (n - 1) * s


def _dims(value):
    if not isinstance(value, (tuple, list, torch.Size)):
        raise Refusal(f"a tensor whose size or stride is a {type(value).__name__}")
    return tuple(value)


def rebuild_tensor(storage, offset, size, stride, *rest):
    """``torch._utils._rebuild_tensor(_v2)``, our way: a checked view of the storage; an archive's is only
    a TensorRef (read by ``materialise``), an in-memory one is copied."""
    if not isinstance(storage, (Storage, ArchiveStorage)):
        raise Refusal("a tensor whose data is not a storage of the archive")
    ref = TensorRef(storage, offset, _dims(size), _dims(stride))
    check_view(storage.numel, ref.offset, ref.size, ref.stride)
    return materialise({"": ref})[""] if isinstance(storage, Storage) else ref


class TorchZip:
    """A torch zip checkpoint opened for reading, every member checked to be stored as it claims."""

    def __init__(self, path):
        self.path = Path(path)
        try:
            self.zip = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
            reason = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise CheckpointError(f"{self.path}: not a readable weights file (corrupt or truncated?): not a zip-format "
                                  f"torch checkpoint ({reason})") from None
        try:
            self._check_members()
        except CheckpointError:
            self.zip.close()
            raise

    def _refuse(self, what):
        raise CheckpointError(f"{self.path}: refused: {what}")

    def _check_members(self):
        infos, seen = self.zip.infolist(), set()
        for info in infos:
            if info.filename in seen:
                self._refuse(f"it holds two zip members named {info.filename!r:.80}")
            seen.add(info.filename)
            if info.compress_type != zipfile.ZIP_STORED or info.compress_size != info.file_size:
                self._refuse(f"zip member {info.filename!r:.80} is compressed ({info.compress_size} bytes that would "
                             f"inflate to {info.file_size}); torch stores its members as they are")
        claimed, size = sum(i.file_size for i in infos), self.path.stat().st_size
        if claimed > size:
            self._refuse(f"its zip members claim {claimed} bytes, more than the file's {size} (a member's sizes "
                         "lie, or members overlap)")
        pickles = [i for i in infos if i.filename.endswith("/data.pkl") and i.filename.count("/") == 1]
        if len(pickles) != 1:
            raise CheckpointError(f"{self.path}: holds {len(pickles)} data.pkl records, expected one (not a torch "
                                  "checkpoint)")
        self.pickle_info = pickles[0]
        self.prefix = self.pickle_info.filename[: -len("data.pkl")]
        if self.pickle_info.file_size > MAX_PICKLE_BYTES:
            self._refuse(f"its data.pkl is {self.pickle_info.file_size} bytes (gnv2 reads at most {MAX_PICKLE_BYTES})")
        order = self.prefix + "byteorder"
        if order in seen and self.read(order).strip() != b"little":
            raise CheckpointError(f"{self.path}: written on a big-endian machine; re-save it on a little-endian one")

    def read(self, name):
        try:
            return self.zip.read(name)
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:
            raise CheckpointError(f"{self.path}: zip member {name!r:.80} is damaged ({e})") from None

    def pickle_bytes(self):
        return self.read(self.pickle_info.filename)

    def storage(self, key, dtype, numel) -> ArchiveStorage:
        """The storage ``data/<key>``, refused unless its member holds exactly ``numel`` elements of ``dtype``."""
        name = f"{self.prefix}data/{key}"
        try:
            info = self.zip.getinfo(name)
        except KeyError:
            raise Refusal(f"its tensor data {name!r:.80} is missing") from None
        if not _is_count(numel):
            raise Refusal(f"{name!r:.80} declares {numel!r:.30} elements")
        storage = ArchiveStorage(self.path, name, dtype, numel)
        if info.file_size != storage.nbytes:
            raise Refusal(f"zip member {name!r:.80} holds {info.file_size} bytes but its pickle declares {numel} "
                          f"{str(dtype).replace('torch.', '')} elements ({storage.nbytes} bytes)")
        return storage

    def close(self):
        self.zip.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _read_storage(archive, storage: ArchiveStorage) -> torch.Tensor:
    info = archive.getinfo(storage.name)
    if info.file_size != storage.nbytes or info.compress_size != info.file_size:
        raise CheckpointError(f"{storage.path}: changed while it was read (zip member {storage.name})")
    with archive.open(info) as f:
        raw = bytearray(f.read(storage.nbytes + 1))
    if len(raw) != storage.nbytes:
        raise CheckpointError(f"{storage.path}: zip member {storage.name} is short ({len(raw)} of {storage.nbytes} "
                              "bytes)")
    return torch.frombuffer(raw, dtype=storage.dtype) if raw else torch.empty(0, dtype=storage.dtype)


def materialise(refs: dict) -> dict:
    """The tensors of checked TensorRefs (name -> TensorRef), each member read once, reads bounded."""
    flats, out, archives = {}, {}, {}
    try:
        for name, ref in refs.items():
            storage = ref.storage
            if isinstance(storage, Storage):
                flat = storage.flat
            else:
                if storage.path not in archives:
                    archives[storage.path] = zipfile.ZipFile(storage.path)
                if storage.name not in flats:
                    flats[storage.name] = _read_storage(archives[storage.path], storage)
                flat = flats[storage.name]
            out[name] = torch.as_strided(flat, ref.size, ref.stride, ref.offset).clone()
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise CheckpointError(f"{next(iter(archives), 'checkpoint')}: its tensor data is damaged ({e})") from None
    finally:
        for archive in archives.values():
            archive.close()
    return out
