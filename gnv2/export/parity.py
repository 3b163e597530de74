"""Proof that an exported file computes what the PyTorch model computed, on real images.

Raw exports are compared output by output (max abs difference over boxes and scores); exports with
in-graph NMS are compared as detections against ``gnv2.runtime.nms.postprocess`` on the torch output.
FP32 ONNX must agree within ``FP32_TOL``. Boxes are pixel coordinates, where 1e-4 is a few float32 ulps:
PyTorch's own FP32 answer is about that far from the exact (float64) one, so the boxes are judged against
that exact answer: an export passes when its boxes are no further from the float64 run of the model than
``FP32_TOL`` or twice PyTorch's own float32 error, whichever is larger. (Judged against PyTorch's FP32
answer instead, an export only slightly less lucky in its rounding than PyTorch failed: the demo's trained
GNV2 at 128 px, export 4.8e-4 px and PyTorch 3.7e-4 px from the exact boxes, 8.5e-4 px apart, over the
7.4e-4 that bound allowed.) FP16/INT8 report their differences (their accuracy is judged by mAP, not by raw
outputs).
"""

import copy
import math

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from gnv2.export.images import sample_frames
from gnv2.runtime.detector import preprocess
from gnv2.runtime.formats import FP32_TOL  # noqa: F401 (the table's; read here by callers and tests)
from gnv2.runtime.loader import open_backend
from gnv2.runtime.nms import postprocess, split_by_image
from gnv2.utils.errors import UserError

CONFIDENT = 0.25  # the anchors whose boxes a user would see: where FP16/INT8 box errors matter


class ParityError(UserError):
    """An export that fails its parity check: it would deploy numbers the PyTorch model does not compute."""

    exit_code = 4


@dataclass
class ParityReport:
    path: str
    source: str  # which images: coco256, a data YAML, synthetic
    images: int
    max_abs_diff: float  # raw exports: all outputs; NMS exports: matched boxes (px)
    max_abs_box: float = float("nan")
    max_abs_score: float = float("nan")
    mean_abs_diff: float = float("nan")
    max_abs_box_confident: float = float("nan")  # boxes of anchors PyTorch scores above CONFIDENT
    torch_f32_box_error: float = float("nan")  # |torch fp32 - torch fp64| on boxes: float32's own noise
    export_f64_box_error: float = float("nan")  # |export - torch fp64| on boxes
    detections_ref: int = -1  # NMS exports only
    detections_export: int = -1
    classes_match: bool = True
    tolerance: float = None
    passed: bool = None

    def line(self):
        if self.detections_ref >= 0:
            body = (f"{self.detections_export}/{self.detections_ref} detections, classes "
                    f"{'match' if self.classes_match else 'DIFFER'}, max box diff {self.max_abs_diff:.3g} px")
        else:
            body = (f"max abs diff {self.max_abs_diff:.3g} (boxes {self.max_abs_box:.3g} px, scores "
                    f"{self.max_abs_score:.3g}), mean {self.mean_abs_diff:.3g}")
            if self.max_abs_box_confident == self.max_abs_box_confident:
                body += f"; boxes scored > {CONFIDENT}: {self.max_abs_box_confident:.3g} px"
            if self.torch_f32_box_error == self.torch_f32_box_error:  # not NaN
                body += (f"; boxes vs float64: export {self.export_f64_box_error:.3g}, "
                         f"torch fp32 {self.torch_f32_box_error:.3g}")
        verdict = "" if self.passed is None else (" [ok]" if self.passed else f" [FAILS tolerance {self.tolerance:g}]")
        return f"parity {self.path} vs PyTorch on {self.images} {self.source} images: {body}{verdict}"

    def as_dict(self):
        return asdict(self)


def check_parity(model, path, imgsz, frames=None, data=None, n=4, tolerance=None, backend=None):
    """ParityReport of the export at ``path`` against ``model`` (the fused FP32 deploy model).

    ``frames`` (BGR arrays) override the image choice; otherwise ``n`` frames from coco256, ``data`` or
    synthetic. ``tolerance`` marks the report passed/failed (raw exports: scores within it, boxes within it
    or within twice PyTorch's float32 error, measured against a float64 run of ``model``).
    """
    source = "given"
    if frames is None:
        frames, source = sample_frames(n, data=data)
    backend = backend or open_backend(path, precision="fp32")  # BF16 has its own, reported, tolerance
    x, _ = preprocess(frames, imgsz)
    with torch.no_grad():
        ref = model.float().eval()(x)
    out = backend.run(x.numpy())
    nms = backend.meta.get("nms")
    if nms:
        report = compare_detections(ref, out, nms, bool(backend.meta.get("end2end")))
    else:
        report = compare_raw(ref.numpy(), out)
        if tolerance is not None:
            report.update(float64_errors(model, x, ref.numpy(), out))
    report.update(path=str(path), source=source, images=len(frames))
    rep = ParityReport(**report)
    if tolerance is not None:
        rep.tolerance = float(tolerance)
        rep.passed = passes(rep, float(tolerance))
    return rep


def passes(rep, tol):
    if rep.detections_ref >= 0:
        return bool(rep.max_abs_diff <= tol and rep.classes_match and rep.detections_ref == rep.detections_export)
    box_bound = max(tol, 2 * rep.torch_f32_box_error)
    return bool(rep.max_abs_score <= tol and rep.export_f64_box_error <= box_bound)


def float64_errors(model, x, ref, out):
    """How far torch FP32 and the export are from the same model run in float64 (box rows)."""
    with torch.no_grad():
        exact = copy.deepcopy(model).double()(x.double()).numpy()[:, :4]
    return dict(torch_f32_box_error=float(np.abs(ref[:, :4] - exact).max()),
                export_f64_box_error=float(np.abs(out[:, :4].astype(np.float64) - exact).max()))


def compare_raw(ref, out):
    if ref.shape != out.shape:
        raise AssertionError(f"export output shape {out.shape} differs from PyTorch's {ref.shape}")
    diff = np.abs(ref.astype(np.float64) - out.astype(np.float64))
    confident = ref[:, 4:].max(1) > CONFIDENT  # (B, A)
    box_diff = diff[:, :4].max(1)  # (B, A)
    return dict(max_abs_diff=float(diff.max()), max_abs_box=float(box_diff.max()),
                max_abs_score=float(diff[:, 4:].max()), mean_abs_diff=float(diff.mean()),
                max_abs_box_confident=float(box_diff[confident].max()) if confident.any() else float("nan"))


def compare_detections(ref, out, nms, end2end):
    """Torch postprocess vs in-graph detections, image by image, each reference row matched to its nearest box."""
    want = postprocess(ref, conf=nms["conf"], iou=nms["iou"], max_det=nms["max_det"], end2end=end2end)
    got = split_by_image(out, len(want))
    n_ref = sum(len(w) for w in want)
    n_out = sum(len(g) for g in got)
    box_diff, classes_match = 0.0, n_ref == n_out
    for w, g in zip(want, got):
        w, g = w.numpy().astype(np.float64), np.asarray(g, np.float64)
        if len(w) == 0 or len(g) == 0:
            classes_match &= len(w) == len(g)
            continue
        dist = np.abs(w[:, None, :4] - g[None, :, :4]).max(-1)  # (n_ref, n_export), L-inf in px
        nearest = dist.argmin(1)  # rows arrive in score order, which ties may permute: match by position
        box_diff = max(box_diff, float(dist[np.arange(len(w)), nearest].max()))
        classes_match &= bool((w[:, 5] == g[nearest, 5]).all()) and len(set(nearest.tolist())) == len(w)
    return dict(max_abs_diff=box_diff, max_abs_box=box_diff, detections_ref=n_ref, detections_export=n_out,
                classes_match=classes_match)


def signal_weights(model, seed=0):
    """Re-draw ``model``'s weights so every layer passes signal; returns the model in eval mode.

    A freshly built zoo model has near-constant outputs (activations shrink layer by layer), so a parity
    check on it proves little. Variance-preserving convs and non-trivial BN statistics make the outputs
    depend on the image and make BN folding do real work: what parity checks of random-weight models
    (the zoo test, ``benchmarks/export_parity.py``) use.
    """
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, nn.Conv2d) and m.weight.requires_grad:
            m.weight.data = torch.randn(m.weight.shape, generator=g) * math.sqrt(1.0 / m.weight[0].numel())
            if m.bias is not None:
                m.bias.data = torch.randn(m.bias.shape, generator=g) * 0.1
        elif isinstance(m, nn.BatchNorm2d):
            c = m.num_features
            m.running_mean = torch.randn(c, generator=g) * 0.2
            m.running_var = torch.rand(c, generator=g) + 0.5
            m.weight.data = torch.rand(c, generator=g) + 0.5
            m.bias.data = torch.randn(c, generator=g) * 0.2
    return model.eval()
