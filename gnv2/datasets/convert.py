"""`gnv2 data convert`: COCO json, Pascal VOC xml and LabelMe json to the YOLO layout (and YOLO -> COCO).

Readers (``convert_coco``, ``convert_tools``) turn each tool's files into Records; ``yolo_writer``
lays them out with a data.yaml.
"""

from gnv2.datasets.convert_coco import read_coco, write_coco_json
from gnv2.datasets.convert_tools import read_labelme, read_voc
from gnv2.datasets.yolo_writer import require_empty_out, write_yolo_dataset
from gnv2.utils.errors import DataError

READERS = {"coco": read_coco, "voc": read_voc, "labelme": read_labelme}

__all__ = ["READERS", "convert", "write_coco_json"]


def convert(kind: str, src, out, images_dir=None, val_fraction=0.2, seed=0, names=None) -> dict:
    """``gnv2 data convert --from KIND SRC --out OUT``: read, then write the YOLO layout; returns a summary."""
    if kind not in READERS:
        raise DataError(f"unknown source format {kind!r}; expected one of {sorted(READERS)}")
    require_empty_out(out, sources=[src, images_dir])  # before reading: a refused --out costs nothing
    records, found = READERS[kind](src, images_dir)
    names = list(names) if names else found
    missing = sorted({lab for r in records for lab in r.labels} - set(names))
    if missing:
        raise DataError(f"{src}: labels {missing} are not in the given names {names}")
    return write_yolo_dataset(records, names, out, val_fraction, seed)
