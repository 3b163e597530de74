"""The YOLO-layout writer that every converter ends in, and the ``Record`` that readers produce.

A box that cannot be kept (empty after clipping to the image) is warned about with the annotation
file it came from, and counted in the summary: never silently lost.
"""

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Union

import numpy as np

from gnv2.datasets.labels import format_label_lines, pixel_to_normalized
from gnv2.utils.boxes import clip_boxes
from gnv2.utils.checks import check_out_dir, check_out_not_in_sources
from gnv2.utils.errors import DataError, UserError
from gnv2.utils.fileio import atomic_copy, atomic_write_bytes, atomic_write_text

LOG = logging.getLogger("gnv2.datasets")


@dataclass
class Record:
    """One image to write: where its bytes come from, its size, and its boxes (xyxy pixels + class names)."""

    source: Union[Path, bytes]
    file_name: str  # output file name (stem + suffix)
    width: int
    height: int
    boxes: np.ndarray  # (N, 4) float64 xyxy pixels
    labels: List[str]
    origin: str  # the annotation file (and element) it came from, for messages
    split: Optional[str] = None


def clean_boxes(record: Record):
    """Clip boxes to the image and drop empty ones; returns (boxes, labels, n_dropped)."""
    b = clip_boxes(np.asarray(record.boxes, np.float64).reshape(-1, 4), (record.height, record.width))
    keep = (b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1])
    for i in np.flatnonzero(~keep):
        LOG.warning("%s: dropped box %d (%s): empty after clipping to the %dx%d image", record.origin, i,
                    record.labels[i], record.width, record.height)
    return b[keep], [lab for lab, k in zip(record.labels, keep) if k], int((~keep).sum())


def require_empty_out(out: Path, why="output folder is not empty", sources=()):
    """Refuse a non-empty ``out``, an unwritable one, or one that is or lies inside a source folder
    (``sources``): a dataset written over old files, or into its own inputs, would mix with them unnoticed."""
    out = check_out_dir(out)
    check_out_not_in_sources(out, sources)
    if out.exists() and any(out.iterdir()):
        raise UserError(f"{out}: {why}; choose a new --out")
    return out


def holdout(n: int, fraction: float, seed: int) -> set:
    """The val split of ``n`` items: the first ``round(n * fraction)`` of a permutation seeded by ``seed``.

    The one hold-out rule of converters, ``gnv2 augment`` and ``gnv2 data synth``: the same seed always
    holds out the same items, and the choice does not depend on file names or order on disk beyond ``n``.
    """
    order = np.random.default_rng(seed).permutation(n)
    return set(order[: int(round(n * fraction))].tolist())


def assign_splits(records, val_fraction: float, seed: int):
    """Keep the splits the source defines; otherwise hold out ``val_fraction`` of images, seeded."""
    if any(r.split for r in records):
        for r in records:
            r.split = r.split or "train"
        return
    val = holdout(len(records), val_fraction, seed)
    for i, r in enumerate(records):
        r.split = "val" if i in val else "train"


def _unique_name(name: str, taken: set) -> str:
    stem, suffix = Path(name).stem, Path(name).suffix
    candidate, k = name, 1
    while candidate.lower() in taken:
        candidate, k = f"{stem}_{k}{suffix}", k + 1
    taken.add(candidate.lower())
    return candidate


def data_yaml_text(names, splits) -> str:
    lines = ["path: ."]
    for split in ("train", "val", "test"):
        if split in splits:
            lines.append(f"{split}: images/{split}")
    lines.append("names:")
    lines += [f"  {i}: {n}" for i, n in enumerate(names)]
    return "\n".join(lines) + "\n"


def write_yolo_dataset(records, names, out, val_fraction=0.2, seed=0) -> dict:
    """Lay ``records`` out as images/<split>/, labels/<split>/ and data.yaml; returns a summary dict."""
    if not records:
        raise DataError("nothing to convert: no annotated images were found")
    out = Path(out)
    require_empty_out(out, sources={Path(r.source).parent for r in records if not isinstance(r.source, bytes)})
    index = {n: i for i, n in enumerate(names)}
    assign_splits(records, val_fraction, seed)
    taken, n_boxes, n_dropped = {}, 0, 0
    for r in records:
        boxes, labels, dropped = clean_boxes(r)
        n_dropped += dropped
        name = _unique_name(r.file_name, taken.setdefault(r.split, set()))
        image_path = out / "images" / r.split / name
        if isinstance(r.source, bytes):
            atomic_write_bytes(image_path, r.source)
        else:
            atomic_copy(r.source, image_path)
        classes = [index[lab] for lab in labels]
        text = format_label_lines(classes, pixel_to_normalized(boxes, r.width, r.height))
        atomic_write_text(out / "labels" / r.split / (Path(name).stem + ".txt"), text)
        n_boxes += len(classes)
    splits = sorted({r.split for r in records})
    yaml_file = out / "data.yaml"
    atomic_write_text(yaml_file, data_yaml_text(names, splits))
    per_split = {s: sum(r.split == s for r in records) for s in splits}
    return {"data": str(yaml_file), "images": len(records), "boxes": n_boxes, "dropped": n_dropped,
            "splits": per_split, "names": list(names)}


def find_image(name: str, candidates, origin: str) -> Path:
    """The first existing ``folder / name`` among ``candidates``; a DataError naming them otherwise.

    ``name`` comes from an annotation file, so it may only name a file inside those folders: an absolute
    path or a ``..`` would make a converter read (and copy into the dataset) any file on the machine.
    """
    rel = Path(str(name).replace("\\", "/"))
    if rel.is_absolute() or ".." in rel.parts:
        raise DataError(f"{origin}: image name {name!r} points outside the image folders; annotation files must "
                        "name images relative to their folder (pass --images DIR for images kept elsewhere)")
    tried = []
    for folder in candidates:
        if folder is None:
            continue
        p = Path(folder) / name
        if p.is_file():
            return p
        tried.append(str(p))
    raise DataError(f"{origin}: image {name!r} not found (looked at {', '.join(tried)}); pass --images DIR")
