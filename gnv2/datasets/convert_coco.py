"""COCO json <-> YOLO. COCO -> YOLO maps the sorted category ids to class 0..nc-1; YOLO -> COCO writes
the ground truth that COCO evaluators read, with the ids that ``gnv2.eval.coco`` uses for predictions
(category id = class index; image id = the numeric file stem when those are unique, else 1..N in
sorted order; annotation ids from 1), so ``gnv2 val --save-json`` results score against this file."""

import json
from pathlib import Path

import numpy as np

from gnv2.datasets.check import check_samples
from gnv2.datasets.config import load_data_config
from gnv2.datasets.imageio import read_image
from gnv2.datasets.yolo_writer import LOG, Record, find_image
from gnv2.utils.checks import check_out_file, check_out_not_in_sources
from gnv2.utils.errors import ConfigError, DataError
from gnv2.utils.fileio import atomic_write_text


def _split_of(json_file: Path):
    stem = json_file.stem.lower()
    for split in ("train", "val", "test"):
        if split in stem:
            return split
    return None


def _load_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: not readable as JSON ({e})") from None


def _coco_files(src: Path):
    if src.is_file():
        return [src]
    files = sorted((src / "annotations").glob("*.json")) if (src / "annotations").is_dir() else []
    files = files or sorted(src.glob("*.json"))
    if not files:
        raise DataError(f"{src}: no COCO .json files (looked in {src} and {src / 'annotations'})")
    return files


def _read_one(path: Path, images_dir):
    data = _load_json(path)
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise DataError(f"{path}: missing the '{key}' list of a COCO annotation file")
    cats = {}
    for i, c in enumerate(data["categories"]):
        if "id" not in c or "name" not in c:
            raise DataError(f"{path}: categories[{i}] needs 'id' and 'name'")
        cats[int(c["id"])] = str(c["name"])
    by_image = {}
    for i, a in enumerate(data["annotations"]):
        bbox = a.get("bbox")
        if not (isinstance(bbox, list) and len(bbox) == 4) or a.get("category_id") not in cats:
            raise DataError(f"{path}: annotations[{i}] needs a 4-number 'bbox' and a known 'category_id'")
        if a.get("iscrowd", 0):
            LOG.warning("%s: annotations[%d] is a crowd region; YOLO has no crowd boxes, skipped", path, i)
            continue
        by_image.setdefault(a["image_id"], []).append((bbox, cats[a["category_id"]]))
    split, records = _split_of(path), []
    folders = [images_dir, path.parent, path.parent / "images", path.parent.parent / "images",
               path.parent.parent / "images" / (split or ""), path.parent.parent]
    for i, im in enumerate(data["images"]):
        origin = f"{path} images[{i}]"
        if "file_name" not in im or "id" not in im:
            raise DataError(f"{origin}: needs 'id' and 'file_name'")
        source = find_image(im["file_name"], folders, origin)
        anns = by_image.get(im["id"], [])
        xywh = np.array([a[0] for a in anns], np.float64).reshape(-1, 4)
        boxes = np.concatenate([xywh[:, :2], xywh[:, :2] + xywh[:, 2:]], 1)
        w, h = int(im.get("width") or 0), int(im.get("height") or 0)
        if not (w and h):
            h, w = read_image(source).shape[:2]
        records.append(Record(source, Path(im["file_name"]).name, w, h, boxes, [a[1] for a in anns], origin, split))
    return records, [cats[k] for k in sorted(cats)]


def read_coco(src, images_dir=None):
    """Records and class names from one COCO json or a folder of them (split named by the file stem)."""
    records, names = [], None
    for path in _coco_files(Path(src)):
        recs, file_names = _read_one(path, images_dir)
        if names is not None and file_names != names:
            raise DataError(f"{path}: categories {file_names} differ from the other files' {names}")
        names = file_names
        records += recs
    return records, names


def coco_image_ids(paths):
    """Numeric stems when all are numeric and unique (COCO's own ids), else 1..N in sorted path order."""
    stems = [Path(p).stem for p in paths]
    if all(s.isdigit() for s in stems) and len(set(stems)) == len(stems):
        return {p: int(s) for p, s in zip(paths, stems)}
    return {p: i for i, p in enumerate(sorted(paths), start=1)}


def _relative_name(image, root):
    image = Path(image)
    return image.relative_to(root).as_posix() if image.is_relative_to(root) else str(image)


def yolo_to_coco(data, split="val", workers=None) -> dict:
    """The COCO annotation dict of one split of a YOLO dataset; bad samples skipped with a warning."""
    cfg = load_data_config(data)
    images = cfg.get(split)
    if not images:
        raise ConfigError(f"{cfg['yaml_file']}: no '{split}' split")
    records = check_samples(images, cfg["nc"], workers, desc="reading labels")
    good = []
    for r in records:
        if r.ok:
            good.append(r)
        else:
            LOG.warning("skipping %s: %s", r.image, r.problems[0])
    ids = coco_image_ids([r.image for r in good])
    coco_images, annotations = [], []
    for r in good:
        h, w = r.shape
        coco_images.append({"id": ids[r.image], "file_name": _relative_name(r.image, cfg["path"]),
                            "width": w, "height": h})
        xyxy = r.rows[:, 1:].astype(np.float64) * np.array([w, h, w, h], np.float64)
        for c, (x1, y1, x2, y2) in zip(r.rows[:, 0].astype(int).tolist(), xyxy.tolist()):
            annotations.append({"id": len(annotations) + 1, "image_id": ids[r.image], "category_id": c,
                                "bbox": [x1, y1, x2 - x1, y2 - y1], "area": (x2 - x1) * (y2 - y1), "iscrowd": 0})
    categories = [{"id": i, "name": n, "supercategory": "none"} for i, n in enumerate(cfg["names"])]
    return {"info": {"description": f"gnv2 ground truth of {cfg['yaml_file']} ({split})"}, "licenses": [],
            "images": coco_images, "annotations": annotations, "categories": categories}


def write_coco_json(data, out, split="val", workers=None) -> Path:
    """Write ``yolo_to_coco`` to ``out`` (a .json file, or a folder that gets ``instances_<split>.json``)."""
    out = Path(out)
    if out.suffix.lower() != ".json":
        out = out / f"instances_{split}.json"
    check_out_not_in_sources(check_out_file(out), [data])  # writable, and never over the data file itself
    atomic_write_text(out, json.dumps(yolo_to_coco(data, split, workers)))
    return out
