"""In-graph NMS (`gnv2 export --nms`) computes what gnv2.runtime.nms.postprocess computes."""

import json

import numpy as np
import pytest
import torch
from torch import nn

from export_helpers import one_torch_thread_per_module, run_cli, sharpen_scores  # noqa: F401 (autouse fixture)
from gnv2.runtime.nms import postprocess
from gnv2.runtime.backends import OnnxBackend
from gnv2.runtime.metadata import read_metadata, set_onnx_metadata
from gnv2.export.nms_graph import DetectionsHead
from gnv2.export.onnx import export_onnx, trace_to_onnx
from gnv2.runtime.onnxfile import write_onnx
from gnv2.export.parity import compare_detections, signal_weights
from gnv2.models import build_model


class PassThrough(nn.Module):
    """A 'model' whose input already is (B, 4+nc, A) predictions, so the graph is post-processing only."""

    def __init__(self, end2end=False):
        super().__init__()
        self.end2end = end2end

    def forward(self, x):
        return x


def random_predictions(b=3, a=2000, nc=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    xy = torch.rand(b, 2, a, generator=g) * 320
    wh = torch.rand(b, 2, a, generator=g) * 60 + 4
    scores = torch.rand(b, nc, a, generator=g) ** 3  # many low, some high, plenty of overlaps and near ties
    return torch.cat([xy, wh, scores], 1)


@pytest.mark.parametrize("end2end", [False, True])
def test_nms_graph_equals_postprocess_on_identical_predictions(end2end, tmp_path):
    preds = random_predictions()
    conf, iou, max_det = 0.2, 0.6, 50
    head = DetectionsHead(PassThrough(end2end), conf, iou, max_det, topk=max_det)
    proto = trace_to_onnx(head, preds[:1], 17, dynamic=False, nms=True)  # batch 1: exercises chunking
    meta = {"names": ["a", "b", "c"], "imgsz": [320, 320], "stride": [8, 16, 32], "nms": {"conf": conf}}
    write_onnx(set_onnx_metadata(proto, meta), tmp_path / "nms.onnx")
    out = OnnxBackend(tmp_path / "nms.onnx").run(preds.numpy())  # batch 3 through a graph traced at batch 1
    report = compare_detections(preds, out, {"conf": conf, "iou": iou, "max_det": max_det}, end2end)
    want = postprocess(preds, conf=conf, iou=iou, max_det=max_det, end2end=end2end)
    assert report["detections_ref"] == sum(len(w) for w in want) > 3 * 20
    assert report["detections_export"] == report["detections_ref"]
    assert report["classes_match"] and report["max_abs_diff"] == 0.0
    per_image = np.bincount(out[:, 0].astype(int), minlength=3)
    assert per_image.max() <= max_det and (per_image > 0).all()
    assert (np.diff(out[out[:, 0] == 0, 5]) <= 0).all(), "rows of an image come sorted by score"


@pytest.mark.parametrize("name, dynamic", [("yolov8n", False), ("yolov8n", True), ("yolov10n", False)])
def test_nms_export_matches_torch_postprocess_on_real_images(name, dynamic, coco256, tmp_path):
    from gnv2.export.parity import check_parity

    model = sharpen_scores(signal_weights(build_model(name, nc=2)))
    path, deploy, meta = export_onnx(model, tmp_path / "m.onnx", imgsz=160, batch=1, dynamic=dynamic, nms=True,
                                     conf=0.3, iou=0.6, max_det=100)
    assert meta["nms"] == {"conf": 0.3, "iou": 0.6, "max_det": 100}
    report = check_parity(deploy, path, 160, n=4, tolerance=0.5)
    print(report.line())
    assert report.detections_ref > 20, "the check needs detections to compare"
    assert report.detections_export == report.detections_ref
    assert report.classes_match and report.max_abs_diff <= 0.5


def read_predictions(folder):
    return {p.name: json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))}


def test_predict_with_nms_onnx_matches_predict_with_pt(trained_synth, tmp_path, capsys):
    """The must-show: `gnv2 predict` on the exported --nms file and on the .pt give the same detections."""
    from gnv2.datasets import load_data_config

    onnx_path = tmp_path / "nms.onnx"
    code, out, err = run_cli(["export", "--weights", trained_synth.weights, "--nms", "--out", onnx_path,
                              "--imgsz", trained_synth.imgsz], capsys)
    assert code == 0, err
    assert "parity" in out and "[ok]" in out
    saved = trained_synth.metrics["conf"]  # no --conf: the graph filters at the weights' best-F1 confidence
    assert saved is not None and read_metadata(onnx_path)["nms"]["conf"] == pytest.approx(saved)
    images = tmp_path / "images"
    images.mkdir()
    for p in load_data_config(trained_synth.data)["val"][:12]:
        (images / p.name).symlink_to(p)
    for weights, folder in ((trained_synth.weights, "pt"), (onnx_path, "onnx")):
        code, out, err = run_cli(["predict", "--weights", weights, "--source", images, "--out", tmp_path / folder,
                                  "--imgsz", trained_synth.imgsz], capsys)
        assert code == 0, err
    pt, ox = read_predictions(tmp_path / "pt"), read_predictions(tmp_path / "onnx")
    assert pt.keys() == ox.keys() and len(pt) == 12
    assert sum(len(r["detections"]) for r in pt.values()) >= 12, "the trained model should find the objects"
    for name in pt:
        a, b = pt[name]["detections"], ox[name]["detections"]
        assert len(a) == len(b), name
        for da in a:
            db = min(b, key=lambda d: max(abs(x - y) for x, y in zip(d["box"], da["box"])))
            assert db["name"] == da["name"]
            np.testing.assert_allclose(db["box"], da["box"], atol=0.5)
