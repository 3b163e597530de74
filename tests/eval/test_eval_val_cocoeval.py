"""COCOeval agrees with our val path: on real photos through `evaluate` (predictions made from the ground
truth, so they exist), and `gnv2 val --max-det 100 --save-json` on a trained model and its ONNX export."""

import json

import pytest
import torch

from gnv2.cli import main as gnv2_main
from gnv2.utils.defaults import load_defaults

pycocotools = pytest.importorskip("pycocotools")
from pycocotools.coco import COCO  # noqa: E402
from pycocotools.cocoeval import COCOeval  # noqa: E402


def coco_ap(out_dir):
    gt = COCO(str(out_dir / "ground_truth.json"))
    dt = gt.loadRes(str(out_dir / "predictions.json"))
    ev = COCOeval(gt, dt, "bbox")
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    return ev.stats[0], ev.stats[1], len(dt.getAnnIds())


def val_json(weights, data, out_dir, capsys, *extra):
    code = gnv2_main(["val", "--weights", str(weights), "--data", str(data), "--max-det", "100", "--save-json",
                      "--json", "--workers", "0", "--out", str(out_dir), *extra])
    assert code == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


class GroundTruthEcho:
    """Stands in for a detector on real images: for the batch being scored it emits every object's box,
    jittered, with a random score (some under another class, some twice), plus random false positives, in
    the head's raw (B, 4 + nc, A) layout, so the whole val path (letterbox, NMS at conf/iou/max_det,
    mapping back to original pixels, COCO json) runs on predictions that exist by construction."""

    def __init__(self, nc, seed=0):
        self.nc, self.rng, self.targets = nc, torch.Generator().manual_seed(seed), None

    def feed(self, loader):
        for batch in loader:
            self.targets = batch["targets"]
            yield batch

    def __call__(self, images):
        b, _, h, w = images.shape
        rows = [self._image(self.targets[self.targets[:, 0] == i], w, h) for i in range(b)]
        out = torch.zeros(b, 4 + self.nc, max(len(r) for r in rows))
        for i, r in enumerate(rows):
            out[i, :, : len(r)] = r.T
        return out

    def _image(self, rows, w, h):
        g, n = self.rng, len(rows)
        boxes = rows[:, 2:6].repeat(2, 1)  # every object twice: NMS must suppress the copy
        size = (boxes[:, 2:] - boxes[:, :2]).repeat(1, 2)
        boxes = boxes + torch.randn(boxes.shape, generator=g) * 0.08 * size
        classes = rows[:, 1].long().repeat(2)
        wrong = torch.rand(2 * n, generator=g) < 0.15
        classes[wrong] = torch.randint(0, self.nc, (int(wrong.sum()),), generator=g)
        extra = 8  # false positives anywhere in the frame
        xy = torch.rand(extra, 2, generator=g) * torch.tensor([w, h])
        wh = torch.rand(extra, 2, generator=g) * torch.tensor([w, h]) * 0.4 + 4
        boxes = torch.cat([boxes, torch.cat([xy, (xy + wh).clamp(max=torch.tensor([w, h]))], 1)])
        classes = torch.cat([classes, torch.randint(0, self.nc, (extra,), generator=g)])
        scores = torch.zeros(len(boxes), self.nc)
        scores[torch.arange(len(boxes)), classes] = torch.rand(len(boxes), generator=g) * 0.95 + 0.01
        xywh = torch.cat([(boxes[:, :2] + boxes[:, 2:]) / 2, boxes[:, 2:] - boxes[:, :2]], 1)
        return torch.cat([xywh, scores], 1)


def test_real_images_match_cocoeval(coco256, tmp_path):
    """The val path on the 128 real val2017 photos: our mAP equals COCOeval's on the json it wrote."""
    from gnv2.datasets import build_dataloader, load_data_config
    from gnv2.eval.validate import evaluate

    cfg = load_data_config(coco256 / "data.yaml")
    names = list(cfg["names"])
    loader = build_dataloader(cfg["val"], names, 320, 16, augment=False, hyp=load_defaults(), workers=0)
    echo = GroundTruthEcho(len(names), seed=256)
    ours = evaluate(echo, echo.feed(loader), names, conf=0.001, iou=0.7, max_det=100, progress=False,
                    save_json_dir=tmp_path)
    predictions = json.loads((tmp_path / "predictions.json").read_text())
    assert len(predictions) > 1000  # exist by construction: checked before they are scored
    ap, ap50, n_dets = coco_ap(tmp_path)
    print(f"ours {ours.map:.4f}/{ours.map50:.4f}, COCOeval {ap:.4f}/{ap50:.4f}, {n_dets} detections")
    assert n_dets == len(predictions) and 0.1 < ap < 0.95
    assert abs(ours.map - ap) <= 0.002
    assert abs(ours.map50 - ap50) <= 0.002
    gt = json.loads((tmp_path / "ground_truth.json").read_text())
    assert len(gt["images"]) == 128 and len(gt["annotations"]) > 500


def test_trained_model_matches_cocoeval(trained_synth, tmp_path, capsys):
    ours = val_json(trained_synth.weights, trained_synth.data, tmp_path, capsys)
    ap, ap50, _ = coco_ap(tmp_path)
    assert ap50 > 0.4  # a model that really detects, so agreement is not agreement on zero
    assert abs(ours["mAP50-95"] - ap) <= 0.002
    assert abs(ours["mAP50"] - ap50) <= 0.002


def test_onnx_export_scores_like_the_pt(trained_synth, tmp_path, capsys):
    from gnv2.export import export

    onnx = export(trained_synth.weights, "onnx", imgsz=trained_synth.imgsz, dynamic=True, parity=False,
                  out=tmp_path / "model.onnx", log=lambda *a: None)
    pt = val_json(trained_synth.weights, trained_synth.data, tmp_path / "pt", capsys)
    ox = val_json(onnx, trained_synth.data, tmp_path / "onnx", capsys)
    assert pt["mAP50"] > 0.4
    assert abs(ox["mAP50"] - pt["mAP50"]) < 0.01 and abs(ox["mAP50-95"] - pt["mAP50-95"]) < 0.01
