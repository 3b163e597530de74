"""``export(model, format, **opts) -> path``: one entry for every format, always followed by a parity check.

Every format starts from the same FP32 ONNX of the fused eval model: ``onnx`` is that file, ``onnx-fp16``
and ``onnx-int8`` rewrite it, ``engine`` hands it to TensorRT. The parity line compares the written
file with the PyTorch model on real images, so a broken export is visible the moment it is made.
"""

import tempfile
from pathlib import Path

from gnv2.export.int8 import WEIGHT_BITS
from gnv2.export.onnx import export_onnx
from gnv2.export.opencv import opencv_model, write_opencv_sidecar
from gnv2.export.parity import FP32_TOL, ParityError, check_parity
from gnv2.runtime.detector import default_conf
from gnv2.runtime.loader import load_model
from gnv2.runtime.metadata import sidecar_path
from gnv2.utils.checks import (MAX_BATCH, check_count, check_fraction, check_imgsz, check_out_file,
                               check_out_not_in_sources)
from gnv2.utils.errors import UserError

FORMATS = ("onnx", "onnx-opencv", "onnx-fp16", "onnx-int8", "engine")
FP32_FORMATS = ("onnx", "onnx-opencv")  # traced straight to the output file
SUFFIX = {"onnx": ".onnx", "onnx-opencv": "-opencv.onnx", "onnx-fp16": "-fp16.onnx", "onnx-int8": "-int8.onnx",
          "engine": ".engine"}
NMS_PARITY_PX = 0.5  # in-graph NMS must reproduce torch postprocess boxes within half a pixel


def default_out(model, weights, fmt):
    stem = weights.with_suffix("") if weights is not None else Path(str(model.model_name))
    return Path(str(stem) + SUFFIX[fmt])


def export(model, format="onnx", imgsz=None, batch=1, dynamic=False, opset=17, nms=False, data=None, out=None,
           conf=None, iou=0.7, max_det=300, calib=None, int8_keep_head=True, int8_weights="auto", parity=True,
           parity_images=4, progress=True, keep_on_parity_fail=False, log=print):
    """Export ``model`` (DetectionModel, ``.pt`` path or zoo name) to ``format``; returns the written path.

    ``nms`` bakes score filtering (``conf``; left out, the best-F1 confidence saved with the weights, else
    0.25, as ``Detector`` and ``gnv2 predict`` choose) and NMS (``iou``, ``max_det``) into ONNX graphs. ``data`` is
    the dataset YAML whose images calibrate INT8 (``calib`` frames) and, failing coco256, check parity;
    ``int8_weights`` is "8", "7" or "auto" (``gnv2.export.int8``: the one closer to FP32 on this CPU).
    A file that fails its parity check is removed (ParityError, exit code 4) unless ``keep_on_parity_fail``.
    """
    if format not in FORMATS:
        raise UserError(f"--format {format!r}: choose one of {', '.join(FORMATS)}")
    batch = check_count(batch, "batch", 1, MAX_BATCH)
    if nms:
        conf = None if conf is None else check_fraction(conf, "conf")
        iou, max_det = check_fraction(iou, "iou"), check_count(max_det, "max_det", 1)
    if calib is not None:
        calib = check_count(calib, "calib", 1)
    if str(int8_weights) not in WEIGHT_BITS:
        raise UserError(f"--int8-weights {int8_weights!r}: choose one of {', '.join(WEIGHT_BITS)}")
    out = None if out is None else check_out_file(out)
    if out is not None and isinstance(model, (str, Path)):
        check_out_not_in_sources(out, [model])  # `--out W.pt` would replace the weights being exported
    if format == "engine":
        from gnv2.runtime.engine import require_tensorrt

        require_tensorrt()  # fail before any work on machines without TensorRT + CUDA
    loaded = load_model(model)  # a zoo name or YAML: random weights (benchmarks, smoke tests)
    model = loaded.model
    if nms and conf is None:
        conf = default_conf(loaded.conf)  # the threshold predict and Detector use for these weights
    imgsz = int(loaded.imgsz or 640) if imgsz is None else check_imgsz(imgsz, int(model.stride.max()))
    out = out or check_out_file(default_out(model, loaded.path, format))
    if format == "onnx-opencv":  # the graph OpenCV 4.5+ DNN imports (gnv2/export/opencv.py)
        model = opencv_model(model, nms=nms, dynamic=dynamic, batch=batch)
    with tempfile.TemporaryDirectory(prefix="gnv2_export_") as tmp:
        fp32 = out if format in FP32_FORMATS else Path(tmp) / "fp32.onnx"
        fp32, deploy, meta = export_onnx(model, fp32, imgsz=imgsz, batch=batch, dynamic=dynamic, opset=opset,
                                         nms=nms, conf=conf, iou=iou, max_det=max_det, fmt=format,
                                         deploy_conf=loaded.conf)
        if format != "onnx":
            int8 = dict(keep_head_fp32=int8_keep_head, weight_bits=int8_weights, progress=progress, log=log)
            write_derived(format, fp32, out, deploy, meta, imgsz, batch, dynamic, data, calib, int8)
    if parity:
        report = run_parity(deploy, out, format, imgsz, nms, data, parity_images)
        log(report.line())
        if report.passed is False and not keep_on_parity_fail:
            for path in (out, sidecar_path(out)):
                path.unlink(missing_ok=True)
            raise ParityError(f"{out}: the export does not compute what the PyTorch model computes (parity line "
                              "above), so it was removed; pass --keep-on-parity-fail to keep it anyway")
    return out


def write_derived(fmt, fp32, out, deploy, meta, imgsz, batch, dynamic, data, calib, int8):
    """onnx-fp16 / onnx-int8 / engine from the FP32 ONNX at ``fp32`` (onnx-opencv: its C++ sidecar)."""
    if fmt == "onnx-opencv":
        return write_opencv_sidecar(out, meta)
    from gnv2.export.int8 import DEFAULT_CALIB, calibration_frames

    if fmt == "onnx-fp16":
        from gnv2.export.fp16 import convert_fp16

        return convert_fp16(fp32, out, deploy, meta)
    frames = None
    if fmt == "onnx-int8" or (fmt == "engine" and calib):
        frames, _ = calibration_frames(data, int(calib or DEFAULT_CALIB))
    if fmt == "onnx-int8":
        from gnv2.export.int8 import quantize_int8

        return quantize_int8(fp32, out, deploy, meta, frames, imgsz, **int8)
    from gnv2.export.tensorrt import build_engine

    return build_engine(fp32, out, meta, imgsz, batch=batch, dynamic=dynamic, int8=frames is not None, frames=frames)


def run_parity(deploy, path, fmt, imgsz, nms, data, n):
    """The format's parity check: FP32 ONNX to FP32_TOL, FP32 in-graph NMS to half a pixel; FP16, INT8 and
    engines are reported (their accuracy is judged by mAP: ``gnv2 val`` on the file)."""
    tolerance = (NMS_PARITY_PX if nms else FP32_TOL) if fmt in FP32_FORMATS else None
    return check_parity(deploy, path, imgsz, data=data, n=n, tolerance=tolerance)
