"""Issue 18, I/O faults: a read-only --out, a file-size limit and a full disk are each one line
``gnv2 CMD: error: ... PATH ...: REASON``, exit 2, no traceback, the inputs untouched and no partial
file under a final name. A read-only --out is found by a real probe file before any work.

Faults are deterministic: a read-only bind mount (harness.read_only), RLIMIT_FSIZE with SIGXFSZ
ignored (harness.run_gnv2's fsize_limit: writes past it fail with EFBIG) and a tiny tmpfs (ENOSPC).
"""

import subprocess
from contextlib import contextmanager

import cv2
import numpy as np
import pytest
from harness import assert_no_partial_files, assert_one_error, read_only, run_gnv2, snapshot
from write_fixtures import fill, frame, make_env, write_frames

PREDICT = ["predict", "--weights", "{pt}", "--imgsz", "64", "--source"]
EXPORT = ["export", "--weights", "{pt}", "--no-parity", "--imgsz", "64", "--out"]
TRAIN = ["train", "--data", "{data}", "--imgsz", "64", "--epochs", "1", "--batch", "2", "--workers", "0", "--out"]

READ_ONLY = {  # every command that writes, its --out on a read-only mount: refused by the probe, up front
    "predict": PREDICT + ["{frames}", "--out", "{out}"],
    "predict-new-subfolder": PREDICT + ["{frames}", "--out", "{out}/new/deeper"],
    "export": EXPORT + ["{out}/m.onnx"],
    "train": TRAIN + ["{out}"],
    "data-synth": ["data", "synth", "--n", "2", "--imgsz", "64", "--out", "{out}/s"],
    "data-convert": ["data", "convert", "--from", "coco", "{coco}", "--out", "{out}/y"],
}

FILE_SIZE = {  # argv, RLIMIT_FSIZE in bytes, words of the error line: the write that crosses the limit
    "train-weights": (TRAIN + ["{out}"], 1_000_000, [".pt"]),
    "export-onnx": (EXPORT + ["{out}/m.onnx"], 1_000_000, ["m.onnx"]),
    "predict-jpeg": (PREDICT + ["{big}", "--out", "{out}"], 100_000, [".jpg"]),
    "predict-video": (PREDICT + ["{clip}", "--out", "{out}"], 60_000, ["clip.mp4"]),
    "convert-weights": (["convert", "{pt}", "--out", "{out}/c.pt"], 100_000, ["c.pt"]),
}

FULL_DISK = {  # argv, tmpfs size: the disk fills during the write
    "predict-jpeg": (PREDICT + ["{big}", "--out", "{out}"], "64k", [".jpg"]),
    "export-onnx": (EXPORT + ["{out}/m.onnx"], "1m", ["m.onnx"]),
}


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    env = make_env(tmp_path_factory.mktemp("io_faults"))
    env["big"] = write_frames(env["root"] / "big", ["n0.jpg", "n1.jpg"], size=512)  # ~0.5 MB JPEGs out
    env["clip"] = env["root"] / "clip.avi"
    video = cv2.VideoWriter(str(env["clip"]), cv2.VideoWriter_fourcc(*"MJPG"), 10, (256, 256))
    for i in range(12):
        video.write(cv2.imdecode(np.frombuffer(frame(i, 256, ".png"), np.uint8), cv2.IMREAD_COLOR))
    video.release()
    return env


def inputs(env):
    """sha256 of every input file; the label caches (``*.gnv2cache.json``, gnv2's own file beside the
    labels, rewritten by any command that reads the dataset) are not inputs."""
    return {k: v for k, v in snapshot(env["root"]).items() if not k.endswith(".gnv2cache.json")}


@contextmanager
def full_disk(folder, size):
    """``folder`` as a tmpfs of ``size`` (root only; skips elsewhere): a write past it fails with ENOSPC."""
    folder.mkdir(parents=True, exist_ok=True)
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                      capture_output=True).returncode:
        pytest.skip("mounting a tmpfs is not allowed here")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], capture_output=True)


@pytest.mark.parametrize("case", sorted(READ_ONLY))
def test_a_read_only_out_is_one_line_before_any_work(case, env, tmp_path):
    before = inputs(env)
    with read_only(tmp_path / "ro") as ro:
        argv = fill(READ_ONLY[case], env, ro)
        result = run_gnv2(*argv, cwd=tmp_path)
        line = assert_one_error(result, argv[0], "Read-only file system", "choose another --out")
        assert str(ro) in line
    assert inputs(env) == before
    assert not any((tmp_path / "ro").iterdir())


@pytest.mark.parametrize("case", sorted(FILE_SIZE))
def test_a_file_size_limit_is_one_line_naming_the_file(case, env, tmp_path):
    argv, limit, words = FILE_SIZE[case]
    argv = fill(argv, env, tmp_path / "out")
    before = inputs(env)
    result = run_gnv2(*argv, cwd=tmp_path, fsize_limit=limit)
    line = assert_one_error(result, argv[0], "cannot write", *words)
    assert "File too large" in line or "stopped after" in line, line
    assert inputs(env) == before
    assert_no_partial_files(tmp_path / "out")
    for name in (w for w in words if not w.startswith(".")):  # the file that failed is not there at all
        assert not list((tmp_path / "out").rglob(name)), name


@pytest.mark.parametrize("case", sorted(FULL_DISK))
def test_a_full_disk_is_one_line_naming_the_file(case, env, tmp_path):
    argv, size, words = FULL_DISK[case]
    before = inputs(env)
    with full_disk(tmp_path / "disk", size) as disk:
        argv = fill(argv, env, disk / "out")
        result = run_gnv2(*argv, cwd=tmp_path)
        assert_one_error(result, argv[0], "cannot write", "No space left on device", *words)
        assert_no_partial_files(disk / "out")
    assert inputs(env) == before


@pytest.mark.parametrize("error", [OSError(28, "No space left on device"), OSError(27, "File too large"),
                                   OSError(30, "Read-only file system")])
def test_an_injected_failing_write_keeps_the_old_file_and_names_the_path(error, tmp_path):
    from gnv2.utils.errors import UserError, WriteError
    from gnv2.utils.fileio import atomic_open

    target = tmp_path / "weights" / "last.pt"
    target.parent.mkdir()
    target.write_bytes(b"the previous epoch")

    class FailingWriter:
        def __init__(self, f):
            self.f = f

        def write(self, data):
            self.f.write(data[:3])
            raise error

    with pytest.raises(WriteError) as raised:
        with atomic_open(target) as f:
            FailingWriter(f).write(b"half of the next epoch")
    assert str(raised.value) == f"cannot write {target}: {error.strerror}"
    assert isinstance(raised.value, UserError) and isinstance(raised.value, OSError)  # both kinds of handler
    assert target.read_bytes() == b"the previous epoch" and sorted(target.parent.iterdir()) == [target]


def test_out_checks_follow_symlinks_and_bind_mounts(tmp_path):
    from gnv2.utils.checks import check_out_not_in_sources
    from gnv2.utils.errors import UserError

    src = write_frames(tmp_path / "src", ["a.png", "sub/b.png"])
    (tmp_path / "link").symlink_to(src)
    refused = [src, src / "sub", src / "new" / "x", tmp_path / "link", tmp_path / "link" / "y", src / "a.png"]
    for out in refused:
        with pytest.raises(UserError, match="source"):
            check_out_not_in_sources(out, [src, src / "a.png"])
    for out in (tmp_path / "other", tmp_path, src / "b.png"):
        assert check_out_not_in_sources(out, [src / "a.png"]) == out
    assert check_out_not_in_sources(src / "sub", [src], inside=False) == src / "sub"  # one image's folder
    mirror = tmp_path / "mirror"
    mirror.mkdir()
    if subprocess.run(["mount", "--bind", str(src), str(mirror)], capture_output=True).returncode:
        pytest.skip("mount --bind is not allowed here")
    try:
        with pytest.raises(UserError, match="lies inside the source folder"):
            check_out_not_in_sources(mirror / "sub", [src])
    finally:
        subprocess.run(["umount", str(mirror)], capture_output=True)
