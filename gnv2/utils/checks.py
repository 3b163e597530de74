"""The checks of what a user types or hands over, made where it enters gnv2 and nowhere else.

The CLI and the Python API (``gnv2.train``, ``Detector``, ``validate_weights``, ``export``, ``predict``,
``ablate``) call these same functions, so both refuse the same inputs with the same one line: a
``UserError`` naming the setting (as its flag) and the value and saying what to use instead, which the
CLI prints and turns into its exit code. Every room may import this module; it imports nothing of ours
but the errors, and torch only to ask whether a GPU is there.
"""

import numbers
from pathlib import Path

from gnv2.utils.errors import UnsupportedError, UserError

DEVICE_FORMS = "cpu, cuda or cuda:N"
MULTI_DEVICE_HINT = ("one gnv2 process runs on one device; to train on several GPUs start one process per GPU "
                     "with torchrun, e.g. `torchrun --standalone --nproc_per_node 2 -m gnv2 train ... --device cuda` "
                     "(README: Multi-GPU)")


def flag(name: str) -> str:
    """The CLI flag of a setting (``max_det`` -> ``--max-det``): what both the CLI and the API messages say."""
    return "--" + str(name).replace("_", "-")


def check_count(value, name, minimum=1) -> int:
    """A whole number >= ``minimum`` (batch >= 1, workers >= 0, max_det >= 1, threads >= 1)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or value != int(value):
        raise UserError(f"{flag(name)} {value!r}: expected a whole number >= {minimum}")
    if value < minimum:
        raise UserError(f"{flag(name)} {value}: must be >= {minimum}")
    return int(value)


def check_positive(value, name) -> float:
    """A number > 0 (a learning rate, a scale)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not value > 0:
        raise UserError(f"{flag(name)} {value!r}: must be a number > 0")
    return float(value)


def check_fraction(value, name) -> float:
    """A number in [0, 1] (score and IoU thresholds)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0 <= value <= 1:
        raise UserError(f"{flag(name)} {value!r}: must be a number between 0 and 1")
    return float(value)


def check_imgsz(imgsz, stride=32, name="imgsz") -> int:
    """A positive multiple of the model's largest stride (the feature maps must tile the image exactly)."""
    stride = int(stride)
    if isinstance(imgsz, bool) or not isinstance(imgsz, numbers.Real) or imgsz != int(imgsz):
        raise UserError(f"{flag(name)} {imgsz!r}: expected a whole number of pixels, a multiple of {stride}")
    imgsz = int(imgsz)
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
    """A folder gnv2 will write into: an existing file there (or above it) is refused before any work."""
    path = Path(path)
    for folder in (path, *path.parents):
        if folder.exists():
            if not folder.is_dir():
                what = "is a file" if folder == path else f"lies under {folder}, which is a file"
                raise UserError(f"{flag(name)} {path}: {what}, not a folder; choose another {flag(name)}")
            break
    return path


def check_out_file(path, name="out") -> Path:
    """A file gnv2 will write: an existing folder of that name (or a file in place of its folder) is refused."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{flag(name)} {path}: is a folder; give the path of the file to write")
    check_out_dir(path.parent, name)
    return path
