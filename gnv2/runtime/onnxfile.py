"""Reading and writing ONNX files with errors a user can act on (one line naming the file)."""

from pathlib import Path

from gnv2.utils.errors import CheckpointError
from gnv2.utils.fileio import atomic_write_bytes


def first_line(e):
    text = str(e).strip()
    return text.splitlines()[0][:200] if text else type(e).__name__


def check_file(path, kind):
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: {kind} file not found")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path}: {kind} file is empty")
    return path


def load_onnx_proto(path, load_weights=True):
    """onnx.load with a one-line CheckpointError for a corrupt or truncated file."""
    import onnx

    path = check_file(path, "ONNX")
    try:
        return onnx.load(str(path), load_external_data=load_weights)
    except Exception as e:  # protobuf DecodeError and friends
        raise CheckpointError(f"{path}: not a readable ONNX model (corrupt or truncated?): {first_line(e)}") from None


def write_onnx(proto, out):
    """Serialise ``proto`` to ``out`` atomically (a crash never leaves half a model behind); the weights
    are inside the one file (gnv2 writes no external-data ONNX: its models are far below protobuf's 2 GB)."""
    atomic_write_bytes(out, proto.SerializeToString())
