"""Shared helpers of the export tests: a tiny real ONNX "detector" whose answer is known (it finds the red
and the green rectangle of a frame), score sharpening for NMS checks, and in-process CLI calls."""

import contextlib
import warnings

import numpy as np
import onnx
import pytest
import torch
from torch import nn

from gnv2.runtime.metadata import set_onnx_metadata


class ColourBoxFinder(nn.Module):
    """(B, 3, S, S) RGB -> (B, 4 + 2, 2): anchor 0 = box of red pixels (class 0), anchor 1 = box of green.

    A real computation on the letterboxed input, so a Detector test checks the letterbox and its inverse
    rather than numbers it was handed.
    """

    def forward(self, x):
        b, _, h, w = x.shape
        xs = torch.arange(w, dtype=x.dtype) + 0.5
        ys = torch.arange(h, dtype=x.dtype) + 0.5
        boxes = []
        for c in (0, 1):
            other = x[:, 1 - c]
            hit = (x[:, c] > 0.5) & (other < 0.5)  # (B, H, W)
            cols, rows = hit.any(1), hit.any(2)  # (B, W), (B, H)
            big = torch.tensor(1e6, dtype=x.dtype)
            x1 = torch.where(cols, xs, big).amin(1) - 0.5
            x2 = torch.where(cols, xs, -big).amax(1) + 0.5
            y1 = torch.where(rows, ys, big).amin(1) - 0.5
            y2 = torch.where(rows, ys, -big).amax(1) + 0.5
            boxes.append(torch.stack([(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1], 1))  # (B, 4)
        box = torch.stack(boxes, 2)  # (B, 4, 2)
        scores = torch.tensor([[0.9, 0.0], [0.0, 0.8]], dtype=x.dtype).expand(b, 2, 2)
        return torch.cat([box, scores], 1)


def frame_with_objects(h, w, person, cow):
    """Dark frame with a red (person) and a green (cow) rectangle at known xyxy pixel boxes."""
    frame = np.full((h, w, 3), 30, np.uint8)
    x1, y1, x2, y2 = person
    frame[y1:y2, x1:x2] = (0, 0, 255)  # BGR red
    x1, y1, x2, y2 = cow
    frame[y1:y2, x1:x2] = (0, 255, 0)
    return frame


def colour_finder_onnx(path, imgsz=320, names=("person", "cow"), model=None):
    """Write ColourBoxFinder (or ``model``, a variant with its output layout) as a gnv2-style ONNX file
    (with metadata) at ``path``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer notes about the constant tensors above
        torch.onnx.export(ColourBoxFinder() if model is None else model, torch.zeros(1, 3, imgsz, imgsz), str(path),
                          dynamo=False, opset_version=17, input_names=["images"], output_names=["output0"])
    proto = onnx.load(str(path))
    meta = {"model_name": "colour-finder", "names": list(names), "nc": len(names), "stride": [8, 16, 32],
            "imgsz": [imgsz, imgsz], "batch": 1, "dynamic": False, "end2end": False, "nms": None,
            "format": "onnx", "gnv2_version": "test", "task": "detect"}
    onnx.save(set_onnx_metadata(proto, meta), str(path))
    return path


def run_cli(argv, capsys):
    """(exit code, stdout, stderr) of ``gnv2 <argv>`` in-process."""
    from gnv2.cli import main

    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def sharpen_scores(model, gain=10.0, shift=2.0):
    """Spread the class logits of a ``signal_weights`` model so scores are well separated (few near-ties), as a
    trained model's are; NMS comparisons are then about semantics, not about float noise at ties."""
    head = model.head
    for branch in (head.one2one_cv3 if model.end2end else head.cv3):
        branch[-1].weight.data *= gain
        branch[-1].bias.data -= shift
    return model


@contextlib.contextmanager
def one_torch_thread():
    """Context for tests: one intra-op thread (2-core CI machines shared by parallel jobs thrash with more)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread_per_module():
    """Imported into a test module, runs every test of that module on one intra-op thread."""
    with one_torch_thread():
        yield
