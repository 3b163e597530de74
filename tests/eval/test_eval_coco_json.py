"""The COCO json files written by the Evaluator, re-scored by pycocotools on real COCO ground truth."""

import json

import cv2
import numpy as np
import pytest
import yaml

from eval_coco_oracle import cocoeval, jittered_predictions
from gnv2.utils.boxes import xywh2xyxy
from gnv2.eval.coco import assign_image_ids
from gnv2.eval.metrics import Evaluator


def read_yolo_split(root, split="val2017"):
    """(image path, (h, w), xyxy pixel boxes, classes) for every image of a YOLO-layout split."""
    items = []
    for image_path in sorted((root / "images" / split).glob("*.jpg")):
        h, w = cv2.imread(str(image_path)).shape[:2]
        label = root / "labels" / split / f"{image_path.stem}.txt"
        rows = np.loadtxt(label, ndmin=2) if label.is_file() and label.stat().st_size else np.zeros((0, 5))
        boxes = xywh2xyxy(rows[:, 1:5] * np.array([w, h, w, h]))
        items.append((str(image_path), (h, w), boxes, rows[:, 0].astype(np.int64)))
    return items


def test_saved_json_rescored_by_cocoeval_matches_on_coco256(coco256, tmp_path):
    names = list(yaml.safe_load((coco256 / "data.yaml").read_text())["names"].values())
    items = read_yolo_split(coco256)
    rng = np.random.default_rng(256)
    ev = Evaluator(names)
    for path, (h, w), boxes, classes in items:
        pred = jittered_predictions(rng, boxes, classes, len(names), w, h, noise=0.06)
        ev.update(path, pred, boxes, classes, image_shape=(h, w))
    m = ev.compute()
    pred_path, gt_path = ev.save_coco_json(tmp_path)

    gt = json.loads(gt_path.read_text())
    assert len(gt["images"]) == len(items) == 128
    assert len(gt["annotations"]) == sum(len(c) for *_, c in items)
    by_id = {im["id"]: im for im in gt["images"]}
    for path, (h, w), _, _ in items[:10]:
        image = by_id[int(path.rsplit("/", 1)[1][:-4])]  # numeric COCO stems become the image ids
        assert (image["height"], image["width"]) == (h, w)
    assert [c["name"] for c in gt["categories"]] == names

    stats, per_class = cocoeval(gt_path, pred_path)
    assert 0.2 < m.map < 0.95
    assert abs(m.map - stats[0]) < 0.002
    assert abs(m.map50 - stats[1]) < 0.002
    assert len(per_class) == len(m.per_class) > 30  # classes without GT in this split are left out by both
    worst = max(abs(m.per_class[names[k]]["AP50-95"] - ap) for k, (ap, _) in per_class.items())
    assert worst < 0.002


def test_image_ids_are_stable_integers():
    assert assign_image_ids([5, 3]) == {5: 5, 3: 3}
    assert assign_image_ids(["a/000000000139.jpg", "b/000000000285.jpg"]) == {
        "a/000000000139.jpg": 139, "b/000000000285.jpg": 285}
    mixed = assign_image_ids(["z/cow.jpg", "a/1.jpg", "b/1.jpg"])  # stems clash: fall back to sorted order
    assert mixed == {"a/1.jpg": 1, "b/1.jpg": 2, "z/cow.jpg": 3}
    assert assign_image_ids(["b/1.jpg", "z/cow.jpg", "a/1.jpg"]) == mixed


def test_predictions_json_holds_xywh_boxes_and_scores(tmp_path):
    ev = Evaluator(["a", "b"])
    ev.update("img/7.jpg", np.array([[10, 20, 40, 60, 0.5, 1], [0, 0, 5, 5, 0.25, 0]]),
              np.array([[10, 20, 40, 60]]), np.array([1]), image_shape=(100, 200))
    pred_path, gt_path = ev.save_coco_json(tmp_path)
    res = json.loads(pred_path.read_text())
    assert res[0] == {"image_id": 7, "category_id": 1, "bbox": [10.0, 20.0, 30.0, 40.0], "score": 0.5}
    gt = json.loads(gt_path.read_text())
    ann = gt["annotations"][0]
    assert (ann["id"], ann["bbox"], ann["area"], ann["iscrowd"]) == (1, [10.0, 20.0, 30.0, 40.0], 1200.0, 0)
    assert gt["images"] == [{"id": 7, "file_name": "7.jpg", "height": 100, "width": 200}]
