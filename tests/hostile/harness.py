"""What every hostile-input and fault test asserts, in one place.

A case runs ``gnv2`` as a real child process (a segfault, a file-size limit or a SIGKILL is only honest
in a process of its own), then checks the promises: an exit code, exactly one ``gnv2 CMD: error:`` line
on stderr (progress bars aside), no traceback, the user's inputs byte-identical, and no partial file
under a final name. Faults are made deterministic: a read-only bind mount (the tests run as root, and
``os.access`` lies to root) and ``RLIMIT_FSIZE`` with SIGXFSZ ignored, so a write fails with EFBIG.
"""

import hashlib
import json
import os
import resource
import signal
import subprocess
import sys
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

TEMP_SUFFIXES = (".tmp", ".part")
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp")


@dataclass
class Result:
    rc: int
    out: str
    err: str

    @property
    def err_lines(self):
        """stderr without progress-bar lines (tqdm redraws with '\\r' and draws '|' bars)."""
        lines = []
        for line in self.err.replace("\r", "\n").splitlines():
            if not line.strip() or "it/s]" in line or "s/it]" in line or "%|" in line:
                continue
            lines.append(line)
        return lines


def run_gnv2(*argv, cwd=None, env=None, fsize_limit=None, timeout=300, stdin=subprocess.DEVNULL):
    """``python -m gnv2 ARGV`` in a child process; ``fsize_limit`` (bytes) caps every file it writes."""
    full_env = dict(os.environ, PYTHONHASHSEED="0", OMP_NUM_THREADS="1")
    full_env.update(env or {})

    def limit():
        if fsize_limit is not None:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the cap fails with EFBIG instead
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize_limit, fsize_limit))

    proc = subprocess.run([sys.executable, "-m", "gnv2", *map(str, argv)], cwd=cwd, env=full_env,
                          capture_output=True, text=True, errors="replace", timeout=timeout,
                          preexec_fn=limit, stdin=stdin)
    return Result(proc.returncode, proc.stdout, proc.stderr)


def assert_one_error(result: Result, command: str, *words, rc=2):
    """Exit ``rc``, no traceback, exactly one ``gnv2 COMMAND: error:`` line naming ``words``."""
    assert "Traceback" not in result.err, result.err
    assert result.rc == rc, f"exit {result.rc}, expected {rc}\nstderr:\n{result.err}"
    lines = result.err_lines
    assert len(lines) == 1, f"expected one error line, got {len(lines)}:\n" + "\n".join(lines)
    assert lines[0].startswith(f"gnv2 {command}: error: "), lines[0]
    for word in words:
        assert word in lines[0], f"{word!r} not in {lines[0]!r}"
    return lines[0]


def snapshot(*roots) -> dict:
    """sha256 of every file under ``roots`` (files or folders), keyed by path."""
    digests = {}
    for root in map(Path, roots):
        paths = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for path in paths:
            digests[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest()
    return digests


def assert_unchanged(before: dict, *roots):
    after = snapshot(*roots)
    assert after == before, f"inputs changed: {sorted(set(after.items()) ^ set(before.items()))[:6]}"


def assert_no_partial_files(root):
    """No temp or .part file left behind; every image decodes in full and every JSON parses."""
    import cv2
    import numpy as np

    root = Path(root)
    if not root.exists():
        return
    for path in root.rglob("*"):
        if not path.is_file():
            continue
        assert not path.name.endswith(TEMP_SUFFIXES), f"temp file left: {path}"
        if path.suffix.lower() in IMAGE_SUFFIXES:
            data = np.frombuffer(path.read_bytes(), np.uint8)
            assert data.size and cv2.imdecode(data, cv2.IMREAD_UNCHANGED) is not None, f"partial image: {path}"
            if path.suffix.lower() in (".jpg", ".jpeg"):
                assert data[-2:].tobytes() == b"\xff\xd9", f"truncated JPEG under its final name: {path}"
        elif path.suffix == ".json":
            json.loads(path.read_text())


@contextmanager
def read_only(folder):
    """``folder`` made read-only by a bind mount for the duration (root only; skips elsewhere)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        pytest.skip("a read-only bind mount needs root")
    if subprocess.run(["mount", "--bind", str(folder), str(folder)], capture_output=True).returncode:
        pytest.skip("mount --bind is not allowed here")
    try:
        if subprocess.run(["mount", "-o", "remount,bind,ro", str(folder)], capture_output=True).returncode:
            pytest.skip("a read-only remount is not allowed here")
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], capture_output=True)
