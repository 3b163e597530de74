"""``export(model, format, **opts) -> path``: one entry for every format, always followed by a parity check.

Every format starts from the same FP32 ONNX of the fused eval model: ``onnx`` is that file, the others are
written from it by the writer the table of formats names (``gnv2.runtime.formats``: FP16 and INT8 rewrite
it, TensorRT parses it, OpenVINO converts it). The model's facts and thresholds come from its deploy card
(``gnv2.runtime.loader.model_card``), so every format carries the same ones. The parity line compares the
written file with the PyTorch model on real images, so a broken export is visible the moment it is made.
"""

import tempfile
from pathlib import Path

from gnv2.export.int8 import WEIGHT_BITS
from gnv2.export.onnx import export_onnx
from gnv2.export.opencv import opencv_model
from gnv2.export.parity import ParityError, check_parity
from gnv2.runtime.formats import EXPORT_FORMATS, call_with, get_format, resolve, switched_format
from gnv2.runtime.loader import load_model, model_card
from gnv2.runtime.metadata import sidecar_path
from gnv2.utils.checks import MAX_BATCH, check_count, check_out_file, check_out_not_in_sources
from gnv2.utils.errors import UserError

FORMATS = EXPORT_FORMATS
NMS_PARITY_PX = 0.5  # in-graph NMS must reproduce torch postprocess boxes within half a pixel


def default_out(model, weights, fmt):
    stem = weights.with_suffix("") if weights is not None else Path(str(model.model_name))
    return Path(str(stem) + get_format(fmt).suffix)


def export(model, format="onnx", imgsz=None, batch=1, dynamic=False, opset=17, nms=False, data=None, out=None,
           conf=None, iou=None, max_det=None, calib=None, int8_keep_head=None, int8_weights="auto", parity=True,
           parity_images=4, progress=True, keep_on_parity_fail=False, int8=False, half=False, log=print):
    """Export ``model`` (DetectionModel, ``.pt`` path or zoo name) to ``format``; returns the written path.

    ``imgsz``, ``conf``, ``iou``, ``max_det`` left out are the model's deploy card's (its trained size and
    best-F1 confidence, else configs/deploy/defaults.yaml); ``nms`` bakes the thresholds into ONNX graphs.
    ``data`` is the dataset YAML whose images calibrate INT8 (``calib`` frames) and, failing coco256, check
    parity; ``int8_keep_head`` keeps the head's last branch convs float in INT8 (True), quantizes them (False),
    or leaves it to the format's writer (None: ONNX INT8 keeps them, OpenVINO INT8 quantizes them, as the
    reference's NNCF export does); ``int8_weights`` is "8", "7" or "auto" (``gnv2.export.int8``: the one
    closer to FP32 on this CPU). ``int8`` / ``half`` are the reference's switches: ``format`` with them names
    the table's INT8 / FP16 entry (``gnv2.runtime.formats.switched_format``: onnx + int8 is onnx-int8), and an
    engine given ``int8`` calibrates as with ``calib``.
    A file that fails its parity check is removed (ParityError, exit code 4) unless ``keep_on_parity_fail``.
    """
    fmt = switched_format(format, int8=int8, half=half)
    batch = check_count(batch, "batch", 1, MAX_BATCH)
    if calib is not None:
        calib = check_count(calib, "calib", 1)
    if str(int8_weights) not in WEIGHT_BITS:
        raise UserError(f"--int8-weights {int8_weights!r}: choose one of {', '.join(WEIGHT_BITS)}")
    out = None if out is None else check_out_file(out)
    if out is not None and isinstance(model, (str, Path)):
        check_out_not_in_sources(out, [model])  # `--out W.pt` would replace the weights being exported
    require_runtime(fmt)  # fail before any work where the format's runtime is missing
    loaded = load_model(model)  # a zoo name or YAML: random weights (benchmarks, smoke tests)
    card = model_card(loaded, imgsz, fmt.name).with_thresholds(conf, iou, max_det)
    model = loaded.model
    out = out or check_out_file(default_out(model, loaded.path, fmt.name))
    if fmt.name == "onnx-opencv":  # the graph OpenCV 4.5+ DNN imports (gnv2/export/opencv.py)
        model = opencv_model(model, nms=nms, dynamic=dynamic, batch=batch)
    with tempfile.TemporaryDirectory(prefix="gnv2_export_") as tmp:
        fp32 = out if fmt.traced else Path(tmp) / "fp32.onnx"
        fp32, deploy, meta = export_onnx(model, fp32, card.size, batch=batch, dynamic=dynamic, opset=opset, nms=nms,
                                         conf=card.conf, iou=card.iou, max_det=card.max_det, fmt=fmt.name,
                                         deploy_conf=card.saved_conf)
        if fmt.writer:
            frames = calibration(fmt, data, calib, int8)
            call_with(resolve(fmt.writer), fp32, out, deploy=deploy, meta=meta, imgsz=card.size, batch=batch,
                      dynamic=dynamic, int8=fmt.int8 or frames is not None, frames=frames,
                      weight_bits=int8_weights, progress=progress, log=log,
                      **({} if int8_keep_head is None else {"keep_head_fp32": bool(int8_keep_head)}))
    if parity:
        report = run_parity(deploy, out, fmt, card.size, nms, data, parity_images)
        log(report.line())
        if report.passed is False and not keep_on_parity_fail:
            for path in (out, sidecar_path(out), *(out.with_suffix(c) for c in fmt.companions)):
                path.unlink(missing_ok=True)
            raise ParityError(f"{out}: the export does not compute what the PyTorch model computes (parity line "
                              "above), so it was removed; pass --keep-on-parity-fail to keep it anyway")
    return out


def require_runtime(fmt):
    if fmt.name == "engine":
        from gnv2.runtime.engine import require_tensorrt

        require_tensorrt()  # names what is missing: the package or a CUDA GPU
    fmt.require()


def calibration(fmt, data, calib, int8=False):
    """Calibration frames for an INT8 format (or an engine given --calib or --int8); None for the others."""
    if not (fmt.int8 or (fmt.name == "engine" and (calib or int8))):
        return None
    from gnv2.export.int8 import DEFAULT_CALIB, calibration_frames

    frames, _ = calibration_frames(data, int(calib or DEFAULT_CALIB))
    return frames


def run_parity(deploy, path, fmt, imgsz, nms, data, n):
    """The format's parity check against its table tolerance (in-graph NMS: half a pixel), run at FP32
    precision; formats without one (FP16, INT8, engines) are reported: ``gnv2 val`` judges their mAP."""
    tolerance = None if fmt.parity_tol is None else (NMS_PARITY_PX if nms else fmt.parity_tol)
    return check_parity(deploy, path, imgsz, data=data, n=n, tolerance=tolerance)
