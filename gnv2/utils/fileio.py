"""Atomic file writes: a crash never leaves a half-written file under the final name.

The temp file is created the way ``open()`` creates files (mode 0666 less the umask), not with
``mkstemp``'s 0600, so a runs folder shared by a team stays readable for everyone the umask allows.
"""

import os
import secrets
from contextlib import contextmanager
from pathlib import Path

TEMP_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)


def _new_temp(folder: Path, name: str):
    """(fd, path) of a fresh ``.<name>.<random>.tmp`` in ``folder``; O_EXCL, so never someone else's file."""
    while True:
        tmp = folder / f".{name}.{secrets.token_hex(6)}.tmp"
        try:
            return os.open(tmp, TEMP_FLAGS, 0o666), tmp
        except FileExistsError:
            continue


@contextmanager
def atomic_open(path, mode="wb"):
    """Yield a file in the target's folder; on success fsync it and rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _new_temp(path.parent, path.name)
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path, data: bytes):
    with atomic_open(path, "wb") as f:
        f.write(data)


def atomic_write_text(path, text: str):
    with atomic_open(path, "w") as f:
        f.write(text)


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
