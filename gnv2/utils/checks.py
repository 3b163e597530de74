"""The checks of what a user types or hands over, made where it enters gnv2 and nowhere else.

The CLI and the Python API (``gnv2.train``, ``Detector``, ``validate_weights``, ``export``, ``predict``,
``ablate``) call these same functions, so both refuse the same inputs with the same one line: a
``UserError`` naming the setting (as its flag) and the value and saying what to use instead, which the
CLI prints and turns into its exit code. Every room may import this module; it imports nothing of ours
but the errors and the write probe (``utils.fileio``), and torch only to ask whether a GPU is there.
"""

import math
import numbers
import os
from pathlib import Path

from gnv2.utils.errors import UnsupportedError, UserError, WriteError
from gnv2.utils.fileio import probe_writable

DEVICE_FORMS = "cpu, cuda or cuda:N"
# Upper bounds, stated once. imgsz: 8192 px is 6.4x the largest size the zoo's recipes use (1280); one
# 8192^2 float input is 805 MB and training there needs far more memory than any machine here, so a larger
# value is a typo (`--imgsz 99999968`) rather than a plan. epochs: a million is beyond any schedule. batch:
# 4096 images of 640 px are 20 GB of input alone. Any other count stays a 32-bit int (threads, seeds, ...).
MAX_IMGSZ = 8192
MAX_EPOCHS = 1_000_000
MAX_BATCH = 4096
MAX_COUNT = 2**31 - 1
# Pixels one image may decode to: 2**27 (134 M, e.g. 11585 x 11585) is above the largest camera sensors
# (about 100 MP) and decodes to 400 MB as 8-bit BGR (1 GB as 16-bit RGBA). A file past it is refused from
# its header, before decoding; the environment variable raises (or lowers) the limit, read at each call.
MAX_IMAGE_PIXELS = 2**27
MAX_IMAGE_PIXELS_ENV = "GNV2_MAX_IMAGE_PIXELS"
MULTI_DEVICE_HINT = ("one gnv2 process runs on one device; to train on several GPUs start one process per GPU "
                     "with torchrun, e.g. `torchrun --standalone --nproc_per_node 2 -m gnv2 train ... --device cuda` "
                     "(README: Multi-GPU)")


def flag(name: str) -> str:
    """The CLI flag of a setting (``max_det`` -> ``--max-det``): what both the CLI and the API messages say."""
    return "--" + str(name).replace("_", "-")


def _finite_real(value) -> bool:
    """A real number that is not a bool, NaN or infinite (``int(inf)`` raises; NaN compares false)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float is finite, and the range check says so
        return True


def check_count(value, name, minimum=1, maximum=MAX_COUNT) -> int:
    """A whole number in [``minimum``, ``maximum``] (batch >= 1, workers >= 0, max_det >= 1, threads >= 1)."""
    if not _finite_real(value) or value != int(value):
        raise UserError(f"{flag(name)} {shown(value)}: expected a whole number from {minimum} to {maximum}")
    if value < minimum:
        raise UserError(f"{flag(name)} {shown(value)}: must be >= {minimum}")
    if value > maximum:
        raise UserError(f"{flag(name)} {shown(value)}: must be <= {maximum}")
    return int(value)


def check_positive(value, name) -> float:
    """A finite number > 0 (a learning rate, a scale)."""
    if not _finite_real(value) or not value > 0:
        finite = "" if _finite_real(value) or not isinstance(value, numbers.Real) else "finite "
        raise UserError(f"{flag(name)} {shown(value)}: must be a {finite}number > 0")
    return float(value)


def shown(value) -> str:
    """``repr(value)`` cut to 40 characters: a 5,000-digit number is no help in an error line."""
    try:
        text = repr(value)
    except ValueError:  # an int beyond Python's digit limit for str()
        return f"(a {value.bit_length()}-bit number)"
    return text if len(text) <= 40 else f"{text[:20]}...({len(text)} characters)"


def check_fraction(value, name) -> float:
    """A number in [0, 1] (score and IoU thresholds)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0 <= value <= 1:
        raise UserError(f"{flag(name)} {value!r}: must be a number between 0 and 1")
    return float(value)


def max_image_pixels() -> int:
    """The pixel cap of one decoded image: $GNV2_MAX_IMAGE_PIXELS when set, else MAX_IMAGE_PIXELS."""
    text = os.environ.get(MAX_IMAGE_PIXELS_ENV, "").strip()
    if not text:
        return MAX_IMAGE_PIXELS
    if not text.isdigit() or not 0 < int(text) <= 2**40:
        raise UserError(f"{MAX_IMAGE_PIXELS_ENV}={text[:40]!r}: expected a whole number of pixels from 1 to 2**40 "
                        f"(default {MAX_IMAGE_PIXELS})")
    return int(text)


def check_imgsz(imgsz, stride=32, name="imgsz") -> int:
    """A positive multiple of the model's largest stride (the feature maps must tile the image exactly),
    at most MAX_IMGSZ."""
    stride = int(stride)
    if not _finite_real(imgsz) or imgsz != int(imgsz):
        raise UserError(f"{flag(name)} {shown(imgsz)}: expected a whole number of pixels, a multiple of {stride}")
    imgsz = int(imgsz)
    if imgsz > MAX_IMGSZ:
        raise UserError(f"{flag(name)} {shown(imgsz)}: must be at most {MAX_IMGSZ} pixels (a multiple of "
                        f"{stride}; e.g. 640 or 1280)")
    if imgsz >= stride and imgsz % stride == 0:
        return imgsz
    lower = imgsz // stride * stride
    use = f"{lower} or {lower + stride}" if lower >= stride else f"{stride} or a larger multiple of it (e.g. 640)"
    raise UserError(f"{flag(name)} {imgsz}: must be a positive multiple of {stride} (the model's largest "
                    f"stride); use {use}")


def check_device(device, name="device"):
    """``device`` as given when this machine can run on it; None for "pick one" (None, '', 'auto').

    Accepts cpu, cuda and cuda:N. A list of devices is refused with how to run DDP instead; a CUDA
    device on a machine without one is an UnsupportedError (exit code 3, like TensorRT without a GPU).
    """
    if device is None or str(device).strip().lower() in ("", "auto"):
        return None
    given = repr(str(device))  # the CLI's `--device 0` arrives as an int, the API's as a str: one message
    text = str(device).strip().lower()
    if "," in text:
        raise UserError(f"{flag(name)} {given}: {MULTI_DEVICE_HINT}")
    if text.isdigit():
        raise UserError(f"{flag(name)} {given}: name the device, e.g. cuda:{text} (or cpu)")
    kind, sep, index = text.partition(":")
    if kind == "cpu" and not sep:
        return "cpu"
    if kind != "cuda" or (sep and not index.isdigit()):
        raise UserError(f"{flag(name)} {given}: not a device gnv2 can run on; use {DEVICE_FORMS}")
    import torch

    if not torch.cuda.is_available():
        raise UnsupportedError(f"{flag(name)} {given}: no CUDA GPU is visible to PyTorch on this machine; "
                               f"use {flag(name)} cpu")
    count = torch.cuda.device_count()
    if sep and int(index) >= count:
        raise UnsupportedError(f"{flag(name)} {given}: this machine has {count} CUDA device(s), "
                               f"cuda:0 to cuda:{count - 1}")
    return text


def check_out_dir(path, name="out") -> Path:
    """A folder gnv2 will write into: an existing file there (or above it), or a folder that cannot be
    written (read-only, no permission: probed with a real file, see ``probe_writable``), is refused
    before any work. Nothing is created: a missing folder is probed at its nearest existing ancestor."""
    path = Path(path)
    for folder in (path, *path.parents):
        if folder.exists():
            if not folder.is_dir():
                what = "is a file" if folder == path else f"lies under {folder}, which is a file"
                raise UserError(f"{flag(name)} {path}: {what}, not a folder; choose another {flag(name)}")
            break
    try:
        probe_writable(path)
    except WriteError as e:
        where = "" if e.path == str(path) else f" (into {e.path})"
        raise WriteError(e.path, e.reason, f"{flag(name)} {path}: cannot write{where}: {e.reason}; "
                                           f"choose another {flag(name)}") from None
    return path


def check_out_not_in_sources(out, sources, name="out", inside=True) -> Path:
    """Refuse an output that is one of ``sources`` or lies inside a source folder: gnv2 never writes
    into or over what it reads (``predict --source DIR --out DIR`` would replace every input image).

    Paths are compared resolved (symlinks followed) and by inode for every existing level, so a
    symlink or a bind mount to a source is caught too. A source file refuses only ``out`` being that
    file; a source folder also refuses ``out`` anywhere under it unless ``inside`` is False (the folder
    of a single input image: ``--out`` may not be that folder, but may be a subfolder of it).
    """
    out = Path(out)
    target = out.resolve()
    levels = [p for p in (target, *target.parents) if p.exists()]
    for source in sources:
        if source is None or not Path(source).exists():
            continue
        source = Path(source)
        is_dir = source.is_dir()
        candidates = levels if (is_dir and inside) else [p for p in levels[:1] if p == target]
        for level in candidates:
            if level.is_dir() != is_dir or not os.path.samefile(level, source):
                continue
            if level == target:
                what = f"is the source {'folder' if is_dir else 'file'} {source}"
            else:
                what = f"lies inside the source folder {source}"
            raise UserError(f"{flag(name)} {out}: {what}; gnv2 never writes into or over its inputs, "
                            f"choose an {flag(name)} outside it")
    return out


def check_out_file(path, name="out") -> Path:
    """A file gnv2 will write: an existing folder of that name (or a file in place of its folder) is refused."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{flag(name)} {path}: is a folder; give the path of the file to write")
    check_out_dir(path.parent, name)
    return path
