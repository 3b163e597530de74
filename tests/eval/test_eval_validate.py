"""evaluate() on real coco256 images with a scripted predictor: box mapping back to the original image,
and agreement with pycocotools on a non-trivial (perturbed) prediction set."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from gnv2.datasets import build_dataloader, load_data_config
from gnv2.utils.boxes import xyxy2xywh
from gnv2.eval.validate import evaluate

pytest.importorskip("pycocotools")
from pycocotools.coco import COCO  # noqa: E402
from pycocotools.cocoeval import COCOeval  # noqa: E402


class ScriptedPredictor:
    """Replays each batch's ground truth as (B, 4+nc, A) output, optionally jittered and with false boxes."""

    def __init__(self, batches, nc, jitter=0.0, false_positives=False, seed=0):
        self.queue = [b["targets"] for b in batches]
        self.nc, self.jitter, self.false_positives = nc, jitter, false_positives
        self.g = torch.Generator().manual_seed(seed)

    def __call__(self, x):
        targets = self.queue.pop(0)
        b, a = x.shape[0], 256
        out = torch.zeros(b, 4 + self.nc, a)
        for i in range(b):
            rows = targets[targets[:, 0] == i][:a // 2]
            n = len(rows)
            boxes = rows[:, 2:6].clone()
            if self.jitter:
                wh = (boxes[:, 2:] - boxes[:, :2]).repeat(1, 2)
                boxes += torch.randn(boxes.shape, generator=self.g) * self.jitter * wh
            out[i, :4, :n] = xyxy2xywh(boxes).T
            scores = torch.rand(n, generator=self.g) * 0.5 + 0.5
            out[i, 4 + rows[:, 1].long(), torch.arange(n)] = scores
            if not self.false_positives:
                continue
            fake = torch.rand(n, 4, generator=self.g) * x.shape[-1] * 0.5  # false positives, low scores
            out[i, :4, n:2 * n] = xyxy2xywh(torch.cat((fake[:, :2], fake[:, :2] + fake[:, 2:] + 4), 1)).T
            out[i, 4 + rows[:, 1].long(), torch.arange(n, 2 * n)] = torch.rand(n, generator=self.g) * 0.6
        return out


@pytest.fixture(scope="module")
def coco_val(coco256):
    cfg = load_data_config(coco256 / "data.yaml")
    loader = build_dataloader(cfg["val"], cfg["names"], 160, 16, augment=False, hyp={}, workers=0, shuffle=False)
    return cfg, loader, list(loader)


def test_perfect_predictions_score_one_and_map_back_to_label_files(coco_val, tmp_path):
    cfg, loader, batches = coco_val
    m = evaluate(ScriptedPredictor(batches, cfg["nc"]), loader, cfg["names"], conf=0.001, iou=1.0, max_det=300,
                 progress=False, save_json_dir=tmp_path)
    assert m.map50 == pytest.approx(1.0) and m.map == pytest.approx(1.0)
    gt = json.loads((tmp_path / "ground_truth.json").read_text())
    by_file = {im["file_name"]: im for im in gt["images"]}
    checked = 0
    for path in cfg["val"][:20]:
        label = Path(str(path).replace("/images/", "/labels/")).with_suffix(".txt")
        rows = np.loadtxt(label, ndmin=2) if label.stat().st_size else np.zeros((0, 5))
        im = by_file[Path(path).name]
        ours = sorted(tuple(a["bbox"]) for a in gt["annotations"] if a["image_id"] == im["id"])
        w, h = im["width"], im["height"]
        ref = sorted((float((r[1] - r[3] / 2) * w), float((r[2] - r[4] / 2) * h), float(r[3] * w), float(r[4] * h))
                     for r in rows)
        assert len(ours) == len(ref)
        # labels travel through the loader's resize + letterbox and back: within a couple of pixels
        assert np.allclose(np.array(ours).reshape(-1, 4), np.array(ref).reshape(-1, 4), atol=2.5)
        checked += len(ref)
    assert checked > 50


def test_perturbed_predictions_agree_with_cocoeval(coco_val, tmp_path):
    cfg, loader, batches = coco_val
    predictor = ScriptedPredictor(batches, cfg["nc"], jitter=0.08, false_positives=True)
    m = evaluate(predictor, loader, cfg["names"], conf=0.001, iou=0.7, max_det=100,
                 progress=False, save_json_dir=tmp_path)
    gt = COCO(str(tmp_path / "ground_truth.json"))
    ev = COCOeval(gt, gt.loadRes(str(tmp_path / "predictions.json")), "bbox")
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    assert 0.2 < m.map < 0.9  # a non-trivial case
    assert abs(m.map - ev.stats[0]) <= 0.002 and abs(m.map50 - ev.stats[1]) <= 0.002


class ModulePredictor(torch.nn.Module):
    """A torch model stand-in: replays the scripted outputs and records the layout of every batch it gets."""

    def __init__(self, scripted):
        super().__init__()
        self.scripted, self.layouts = scripted, []
        self.dummy = torch.nn.Parameter(torch.zeros(1))  # on the CPU: where evaluate() looks for the device

    def forward(self, x):
        self.layouts.append((x.is_contiguous(memory_format=torch.channels_last), x.is_contiguous()))
        return self.scripted(x)


def test_a_torch_model_on_the_cpu_gets_channels_last_batches_and_the_same_scores(coco_val):
    cfg, loader, batches = coco_val
    kw = dict(conf=0.001, iou=0.7, max_det=100, progress=False)
    plain = evaluate(ScriptedPredictor(batches, cfg["nc"], jitter=0.08, false_positives=True), loader,
                     cfg["names"], **kw)
    module = ModulePredictor(ScriptedPredictor(batches, cfg["nc"], jitter=0.08, false_positives=True))
    m = evaluate(module, loader, cfg["names"], **kw)
    assert module.layouts and all(cl and not nchw for cl, nchw in module.layouts)
    assert m.map50 == plain.map50 and m.map == plain.map


def test_a_real_model_scores_the_same_in_either_layout():
    """The layout is a speed choice only: a yolov8n's decoded outputs agree to float rounding."""
    from gnv2.models import build_model

    torch.manual_seed(0)
    model = build_model("yolov8n", nc=2).eval()
    x = torch.rand(2, 3, 128, 128)
    with torch.no_grad():
        a = model(x)[0]
        b = model(x.contiguous(memory_format=torch.channels_last))[0]
    assert torch.allclose(a, b, rtol=1e-4, atol=1e-3)
