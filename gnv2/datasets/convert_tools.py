"""Per-image annotation files of labelling tools: Pascal VOC xml (labelImg, CVAT export) and LabelMe json.

VOC corners are 1-based inclusive pixel indices, so pixel ``xmin`` starts at continuous coordinate
``xmin - 1`` and pixel ``xmax`` ends at ``xmax``. LabelMe shapes become the box around their points.
"""

import base64
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from gnv2.datasets.imageio import ImageDecodeError, decode_image, read_image
from gnv2.datasets.yolo_writer import LOG, Record, find_image
from gnv2.utils.errors import DataError
from gnv2.utils.yaml_io import read_text


def _image_size(source, origin):
    try:
        image = decode_image(source) if isinstance(source, bytes) else read_image(source)
    except ImageDecodeError as e:
        raise DataError(f"{origin}: its image cannot be read: {e}") from None
    return image.shape[1], image.shape[0]


# ---------------------------------------------------------------- Pascal VOC
def _voc_splits(root: Path):
    """{image stem: split} from ImageSets/Main/{train,val,test,trainval}.txt when present."""
    folder = root / "ImageSets" / "Main"
    splits = {}
    for name, split in (("trainval", "train"), ("train", "train"), ("val", "val"), ("test", "test")):
        f = folder / f"{name}.txt"
        if f.is_file():
            for line in read_text(f, "VOC image set list").split():  # a latin-1 byte: one line naming file:line
                splits[line] = split  # later files win: train.txt/val.txt refine trainval.txt
    return splits


def _voc_number(obj, tag, xml_file, i):
    node = obj.find(f"bndbox/{tag}")
    try:
        return float(node.text)
    except (AttributeError, TypeError, ValueError):
        raise DataError(f"{xml_file}: object {i} has no numeric bndbox/{tag}") from None


def _read_voc_file(xml_file: Path, root: Path, images_dir, splits):
    try:
        tree = ET.parse(xml_file).getroot()
    except ET.ParseError as e:
        raise DataError(f"{xml_file}: not valid XML ({e})") from None
    filename = (tree.findtext("filename") or "").strip() or xml_file.with_suffix(".jpg").name
    folders = [images_dir, root / "JPEGImages", xml_file.parent, xml_file.parent.parent / "JPEGImages"]
    source = find_image(filename, folders, str(xml_file))
    w, h = int(float(tree.findtext("size/width") or 0)), int(float(tree.findtext("size/height") or 0))
    if not (w and h):
        w, h = _image_size(source, str(xml_file))
    boxes, labels = [], []
    for i, obj in enumerate(tree.findall("object")):
        name = (obj.findtext("name") or "").strip()
        if not name:
            raise DataError(f"{xml_file}: object {i} has no <name>")
        x1, y1, x2, y2 = (_voc_number(obj, t, xml_file, i) for t in ("xmin", "ymin", "xmax", "ymax"))
        boxes.append((x1 - 1, y1 - 1, x2, y2))
        labels.append(name)
    return Record(source, source.name, w, h, np.array(boxes, np.float64).reshape(-1, 4), labels, str(xml_file),
                  splits.get(Path(filename).stem) or splits.get(xml_file.stem))


def read_voc(src, images_dir=None):
    """Records and sorted class names from a VOC folder (Annotations/ or any *.xml under it)."""
    root = Path(src)
    if not root.is_dir():
        raise DataError(f"{root}: expected a VOC folder (with Annotations/ and JPEGImages/)")
    ann = root / "Annotations"
    files = sorted(ann.glob("*.xml")) if ann.is_dir() else sorted(root.rglob("*.xml"))
    if not files:
        raise DataError(f"{root}: no VOC .xml files found")
    splits = _voc_splits(root)
    records = [_read_voc_file(f, root, images_dir, splits) for f in files]
    return records, sorted({lab for r in records for lab in r.labels})


# ---------------------------------------------------------------- LabelMe
def _shape_box(shape, origin):
    """Box of one LabelMe shape, or None for shapes without area (points, lines)."""
    pts = np.asarray(shape.get("points") or [], np.float64).reshape(-1, 2)
    kind = shape.get("shape_type") or "polygon"
    if kind == "circle" and len(pts) == 2:
        r = float(np.hypot(*(pts[1] - pts[0])))
        return pts[0, 0] - r, pts[0, 1] - r, pts[0, 0] + r, pts[0, 1] + r
    if kind in ("rectangle", "polygon") and len(pts) >= 2:
        return pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()
    LOG.warning("%s: %s shape %r has no area, skipped", origin, kind, shape.get("label"))
    return None


def _labelme_image(data, json_file: Path, images_dir):
    """(source, file name): the image beside the json (or in ``images_dir``), else its embedded bytes."""
    name = Path(str(data.get("imagePath") or json_file.with_suffix(".jpg").name).replace("\\", "/"))
    for folder in (images_dir, json_file.parent):
        if folder is not None and (Path(folder) / name).is_file():
            return Path(folder) / name, name.name
        if folder is not None and (Path(folder) / name.name).is_file():
            return Path(folder) / name.name, name.name
    if data.get("imageData"):
        return base64.b64decode(data["imageData"]), name.name
    raise DataError(f"{json_file}: image {str(name)!r} not found and no imageData embedded; pass --images DIR")


def _read_labelme_file(json_file: Path, images_dir):
    try:
        data = json.loads(json_file.read_text())
    except (OSError, ValueError) as e:
        raise DataError(f"{json_file}: not readable as JSON ({e})") from None
    if not isinstance(data, dict) or "shapes" not in data:
        return None
    source, name = _labelme_image(data, json_file, images_dir)
    w, h = int(data.get("imageWidth") or 0), int(data.get("imageHeight") or 0)
    if not (w and h):
        w, h = _image_size(source, str(json_file))
    boxes, labels = [], []
    for i, shape in enumerate(data["shapes"]):
        box = _shape_box(shape, f"{json_file} shapes[{i}]")
        if box is not None:
            boxes.append(box)
            labels.append(str(shape.get("label", "")).strip())
    if "" in labels:
        raise DataError(f"{json_file}: a shape has an empty label")
    return Record(source, name, w, h, np.array(boxes, np.float64).reshape(-1, 4), labels, str(json_file))


def read_labelme(src, images_dir=None):
    """Records and sorted class names from a folder of LabelMe .json files (searched recursively)."""
    root = Path(src)
    files = [root] if root.is_file() else sorted(root.rglob("*.json"))
    records = [r for r in (_read_labelme_file(f, images_dir) for f in files) if r is not None]
    if not records:
        raise DataError(f"{root}: no LabelMe .json files (with 'shapes') found")
    return records, sorted({lab for r in records for lab in r.labels})
