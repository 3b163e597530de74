"""COCO json files: our detections in the results format and our ground truth as an annotation file.

Both are written from the very arrays the Evaluator scored, so pycocotools can re-score a run and
anyone can feed the files to their own COCO tooling. Category ids are our class indices (0-based),
and every annotation id starts at 1 because pycocotools reads id 0 as "unmatched".
"""

import json
from pathlib import Path

import numpy as np

from gnv2.utils.fileio import atomic_write_text

from gnv2.utils.boxes import xyxy2ltwh

BBOX_DECIMALS = 3  # a thousandth of a pixel: far below labelling precision, keeps files small
SCORE_DECIMALS = 6


def assign_image_ids(keys):
    """Stable integer COCO ids for the Evaluator's image keys (ints, or paths such as '.../000000000139.jpg').

    Integers are kept; otherwise numeric file stems are used when they are unique (COCO's own ids);
    otherwise the keys' sorted order gives 1..N. The same set of images always gets the same ids,
    whatever order the loader or the ranks delivered them in.
    """
    keys = list(keys)
    if all(isinstance(k, (int, np.integer)) and not isinstance(k, bool) for k in keys):
        return {k: int(k) for k in keys}
    stems = [Path(str(k)).stem for k in keys]
    if all(s.isdigit() for s in stems) and len(set(stems)) == len(stems):
        return {k: int(s) for k, s in zip(keys, stems)}
    return {k: i for i, k in enumerate(sorted(keys, key=str), start=1)}


def coco_results(image_ids, preds):
    """Results list ``[{image_id, category_id, bbox [x, y, w, h], score}]`` from (N, 6) xyxy predictions."""
    results = []
    for image_id, pred in zip(image_ids, preds):
        pred = np.asarray(pred, dtype=np.float64).reshape(-1, 6)
        bbox = np.round(xyxy2ltwh(pred[:, :4]), BBOX_DECIMALS).tolist()
        scores = np.round(pred[:, 4], SCORE_DECIMALS).tolist()
        classes = pred[:, 5].astype(np.int64).tolist()
        results.extend(
            {"image_id": int(image_id), "category_id": c, "bbox": b, "score": s}
            for b, s, c in zip(bbox, scores, classes)
        )
    return results


def coco_ground_truth(image_ids, gt_boxes, gt_classes, names, shapes=None, file_names=None):
    """A COCO annotation dict (images, annotations, categories) from per-image xyxy boxes and classes.

    ``shapes`` are (h, w) of the original images; an image without one is written without size
    (pycocotools does not need it for box AP). Areas are box areas, as there are no masks.
    """
    n = len(image_ids)
    shapes = shapes if shapes is not None else [None] * n
    file_names = file_names if file_names is not None else [None] * n
    images, annotations = [], []
    for image_id, boxes, classes, shape, file_name in zip(image_ids, gt_boxes, gt_classes, shapes, file_names):
        images.append(_image_entry(int(image_id), shape, file_name))
        bbox = xyxy2ltwh(np.asarray(boxes, dtype=np.float64).reshape(-1, 4))
        area = bbox[:, 2] * bbox[:, 3]
        first = len(annotations) + 1
        annotations.extend(
            {"id": first + i, "image_id": int(image_id), "category_id": c, "bbox": b, "area": a, "iscrowd": 0}
            for i, (b, a, c) in enumerate(zip(bbox.tolist(), area.tolist(), np.asarray(classes, np.int64).tolist()))
        )
    categories = [{"id": i, "name": str(name), "supercategory": "none"} for i, name in enumerate(names)]
    info = {"description": "gnv2 ground truth", "version": "1.0"}
    return {"info": info, "licenses": [], "images": images, "annotations": annotations, "categories": categories}


def _image_entry(image_id, shape, file_name):
    entry = {"id": image_id, "file_name": file_name if file_name is not None else str(image_id)}
    if shape is not None:
        entry["height"], entry["width"] = int(shape[0]), int(shape[1])
    return entry


def write_predictions_json(path, image_ids, preds):
    """Write the COCO results file atomically; returns its Path."""
    return _write_json(path, coco_results(image_ids, preds))


def write_gt_json(path, image_ids, gt_boxes, gt_classes, names, shapes=None, file_names=None):
    """Write the COCO ground-truth file atomically; returns its Path."""
    return _write_json(path, coco_ground_truth(image_ids, gt_boxes, gt_classes, names, shapes, file_names))


def _write_json(path, obj):
    path = Path(path)
    atomic_write_text(path, json.dumps(obj, separators=(",", ":")))
    return path
