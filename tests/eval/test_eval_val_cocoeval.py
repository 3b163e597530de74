"""`gnv2 val --max-det 100 --save-json` agrees with pycocotools' COCOeval on the files it wrote."""

import json

import pytest

from gnv2.cli import main as gnv2_main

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


@pytest.fixture(scope="module")
def coco_model(coco256, tmp_path_factory):
    """yolov8n trained briefly on the real coco256 images, so its predictions are real (if poor)."""
    from gnv2.train import train

    run = train("yolov8n", coco256 / "data.yaml", imgsz=128, epochs=4, batch=8, workers=1, optimizer="AdamW",
                lr0=0.004, momentum=0.9, nbs=8, warmup_epochs=0, warmup_bias_lr=0.0, mosaic=0.0, close_mosaic=0,
                val=False, plots=False, out=tmp_path_factory.mktemp("coco_runs"), name="coco")
    return run / "weights" / "best.pt"


def test_real_images_match_cocoeval(coco256, coco_model, tmp_path, capsys):
    ours = val_json(coco_model, coco256 / "data.yaml", tmp_path, capsys, "--imgsz", "128")
    ap, ap50, n_dets = coco_ap(tmp_path)
    assert n_dets > 1000  # up to 100 real detections on each of the 128 images
    assert abs(ours["mAP50-95"] - ap) <= 0.002
    assert abs(ours["mAP50"] - ap50) <= 0.002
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
