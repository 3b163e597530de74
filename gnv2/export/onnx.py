"""Fused eval model -> ONNX (TorchScript exporter, opset 17), simplified with onnxslim, metadata attached.

The fused eval model is what every later format starts from: FP16 and INT8 rewrite this file, TensorRT
parses it. BN is folded before tracing (fewer nodes, identical maths up to float rounding) and onnxslim
then folds the constant anchor/stride arithmetic of the head.
"""

import io
import warnings
from pathlib import Path

import onnx
import torch

from gnv2.export.nms_graph import DetectionsHead
from gnv2.runtime.backends import deploy_copy
from gnv2.runtime.metadata import build_metadata, set_onnx_metadata
from gnv2.runtime.onnxfile import write_onnx
from gnv2.utils.errors import UnsupportedError

INPUT_NAME = "images"
RAW_OUTPUT = "output0"
NMS_OUTPUT = "detections"


def dynamic_axes(nms):
    axes = {INPUT_NAME: {0: "batch", 2: "height", 3: "width"}}
    axes[NMS_OUTPUT if nms else RAW_OUTPUT] = {0: "detections"} if nms else {0: "batch", 2: "anchors"}
    return axes


def trace_to_onnx(module, example, opset, dynamic, nms):
    """Trace ``module`` on ``example`` into an ONNX ModelProto (in memory)."""
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # tracer chatter about constant anchors and the legacy exporter
        torch.onnx.export(
            module, example, buf, dynamo=False, opset_version=int(opset), do_constant_folding=True,
            input_names=[INPUT_NAME], output_names=[NMS_OUTPUT if nms else RAW_OUTPUT],
            dynamic_axes=dynamic_axes(nms) if dynamic else None,
        )
    return onnx.load_from_string(buf.getvalue())


def slim(proto):
    """onnxslim's constant folding and dead-node removal; the original is kept if slimming fails."""
    import onnxslim

    try:
        return onnxslim.slim(proto)
    except Exception as e:  # a slimmer bug must not cost the user the export
        warnings.warn(f"onnxslim failed ({type(e).__name__}: {e}); keeping the unsimplified graph")
        return proto


def nms_settings(conf, iou, max_det):
    return {"conf": float(conf), "iou": float(iou), "max_det": int(max_det)}


def export_onnx(model, out, imgsz, batch=1, dynamic=False, opset=17, nms=False, conf=None, iou=None,
                max_det=None, fmt="onnx", deploy_conf=None):
    """Write ``model`` as ONNX to ``out``; returns (path, the deploy model that was traced, metadata).

    ``imgsz`` is the checked size of the model's deploy card (``gnv2.runtime.loader.model_card``);
    ``nms`` bakes the card's ``conf``, ``iou`` and ``max_det`` into the graph. ``deploy_conf`` (the weights'
    saved best-F1 confidence) goes into the metadata as ``conf``.
    """
    if int(opset) < 11:
        raise UnsupportedError(f"--opset {opset}: gnv2 exports need opset >= 11 (NonMaxSuppression, Range)")
    if nms and None in (conf, iou, max_det):
        raise TypeError("export_onnx(nms=True) needs conf, iou and max_det (the deploy card's thresholds)")
    deploy = deploy_copy(model)
    imgsz = int(imgsz)
    example = torch.zeros(int(batch), 3, imgsz, imgsz)
    settings = nms_settings(conf, iou, max_det) if nms else None
    module = deploy
    if nms:
        anchors = int(deploy(example[:1]).shape[-1])
        module = DetectionsHead(deploy, conf, iou, max_det, topk=min(int(max_det), anchors * deploy.nc))
    proto = slim(trace_to_onnx(module, example, opset, dynamic, nms))
    meta = build_metadata(model, imgsz, fmt, batch=batch, dynamic=dynamic, nms=settings, conf=deploy_conf)
    set_onnx_metadata(proto, meta)
    proto.producer_name = "gnv2"
    write_onnx(proto, out)
    return Path(out), deploy, meta
