"""Atomic file writes: a crash never leaves a half-written file under the final name.

Every file gnv2 writes under a final name (images, JSON, CSV, YAML, weights, ONNX) is encoded in
memory and handed to ``atomic_open`` / ``atomic_write_bytes``: a temp file in the same folder, fsync,
rename. A SIGKILL, a full disk or a file-size limit leaves at most a ``.*.tmp`` that no reader takes
for the real thing, and any OSError becomes one ``WriteError`` naming the final path and the reason.

The temp file is created the way ``open()`` creates files (mode 0666 less the umask), not with
``mkstemp``'s 0600, so a runs folder shared by a team stays readable for everyone the umask allows.
"""

import os
import secrets
import shutil
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

from gnv2.utils.errors import WriteError

TEMP_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
TEMP_NAME_CHARS = 100  # the temp name adds ~20 characters; NAME_MAX is 255 bytes


def _new_temp(folder: Path, name: str):
    """(fd, path) of a fresh ``.<name>.<random>.tmp`` in ``folder``; O_EXCL, so never someone else's file."""
    while True:
        tmp = folder / f".{name[:TEMP_NAME_CHARS]}.{secrets.token_hex(6)}.tmp"
        try:
            return os.open(tmp, TEMP_FLAGS, 0o666), tmp
        except FileExistsError:
            continue


def make_dirs(folder) -> Path:
    """``mkdir -p`` whose failure (a read-only parent, a file in the way) is one WriteError."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise WriteError(folder, e) from None
    return folder


@contextmanager
def atomic_open(path, mode="wb"):
    """Yield a file in the target's folder; on success fsync it and rename it over ``path``.

    Any OSError on the way (creating the folder or the temp file, writing, flushing, renaming) removes
    the temp file and is raised as a WriteError naming ``path``.
    """
    path = Path(path)
    make_dirs(path.parent)
    try:
        fd, tmp = _new_temp(path.parent, path.name)
    except OSError as e:
        raise WriteError(path, e) from None
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except BaseException as e:
        _remove_quietly(tmp)
        if isinstance(e, OSError) and not isinstance(e, WriteError):
            raise WriteError(path, e) from None
        raise


def atomic_write_bytes(path, data: bytes):
    with atomic_open(path, "wb") as f:
        f.write(data)


def atomic_write_text(path, text: str):
    with atomic_open(path, "w") as f:
        f.write(text)


def atomic_copy(src, dst):
    """Copy the bytes of ``src`` to ``dst`` atomically (a dataset's untouched images and labels)."""
    with open(src, "rb") as source, atomic_open(dst, "wb") as f:
        shutil.copyfileobj(source, f)


def probe_writable(folder) -> Path:
    """Create and remove a file in ``folder`` (or, when it does not exist yet, in its nearest existing
    ancestor, so nothing is created for a command that fails later); a WriteError when that fails.

    ``os.access`` answers for the permission bits only, and to root it says yes even on a read-only
    mount: the only honest test is a real file.
    """
    folder = Path(folder)
    existing = next((p for p in (folder, *folder.parents) if p.exists()), Path("."))
    try:
        fd, tmp = _new_temp(existing, "gnv2-write-probe")
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise WriteError(existing, e) from None
    return existing


def next_run_dir(out, name, exist_ok=False) -> Path:
    """out/name, or out/name2, out/name3, ... when it already exists: the one run-folder rule (train, val).
    Nothing is created; the caller makes the folder when it first writes."""
    base = Path(out) / name
    if exist_ok or not base.exists():
        return base
    n = 2
    while (Path(out) / f"{name}{n}").exists():
        n += 1
    return Path(out) / f"{name}{n}"


def safe_name(text: str) -> str:
    """``text`` with each byte that is not valid UTF-8 (a surrogate escape of the file system) as ``%XX``."""
    return "".join(f"%{ord(c) - 0xDC00:02X}" if 0xDC80 <= ord(c) <= 0xDCFF else c for c in str(text))


def output_stems(paths, root=None) -> list:
    """The output stem of each input: its own stem, unless two inputs share it (``a.jpg`` and ``a.png``
    in one folder, ``cam1/a.jpg`` and ``cam2/a.jpg``); then each of those is named after its whole path
    under ``root`` (default: its folder's name and its own) with ``/`` as ``_`` (``a.png`` ->
    ``a.png.jpg``, ``cam1_a.jpg`` -> ``cam1_a.jpg.jpg``). Compared case-blind, so the outputs stay apart
    on a case-insensitive disk too; a name still taken gets ``_2``, ``_3`` ..."""
    stems = [safe_name(Path(p).stem) for p in paths]
    counts = Counter(s.lower() for s in stems)
    names, taken = [], set()
    for path, stem in zip(paths, stems):
        if counts[stem.lower()] > 1:
            path = Path(path)
            rel = path.relative_to(root) if root is not None else Path(path.parent.name, path.name)
            stem = safe_name("_".join(rel.parts))
        name, k = stem, 2
        while name.lower() in taken:
            name, k = f"{stem}_{k}", k + 1
        taken.add(name.lower())
        names.append(name)
    return names


def _remove_quietly(path):
    try:
        os.unlink(path)
    except OSError:
        pass


def _fsync_dir(folder):
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
