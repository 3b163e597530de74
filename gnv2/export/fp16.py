"""FP16 ONNX: half-precision weights and compute, FP32 inputs and outputs, FP32 decode tail.

Uses the float16 converter that ships inside onnxruntime (``onnxruntime.transformers.float16``), so no
extra dependency; it inserts the boundary casts itself (``keep_io_types``). The head's decode tail
stays FP32 (see ``gnv2.export.precision``): box coordinates in pixels do not fit FP16's spacing.
"""

from gnv2.export.precision import full_precision_nodes
from gnv2.runtime.metadata import set_onnx_metadata
from gnv2.runtime.onnxfile import load_onnx_proto, write_onnx
from gnv2.utils.errors import UnsupportedError


def float16_converter():
    try:
        from onnxruntime.transformers.float16 import convert_float_to_float16
    except ImportError as e:
        raise UnsupportedError(f"onnx-fp16 needs onnxruntime's float16 converter, which this onnxruntime lacks "
                               f"({e}); upgrade onnxruntime") from None
    return convert_float_to_float16


def convert_fp16(src, dst, deploy, meta):
    """Rewrite the FP32 export ``src`` as FP16 at ``dst`` (``deploy``: the traced deploy model, for node scopes)."""
    proto = load_onnx_proto(src)
    keep = full_precision_nodes(proto, deploy, last_convs=False)
    half = float16_converter()(proto, keep_io_types=True, node_block_list=keep)
    set_onnx_metadata(half, meta)
    write_onnx(half, dst)
    return dst
