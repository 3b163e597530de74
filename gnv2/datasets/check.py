"""The dataset checker: every image and label read once, every problem named with file, line, reason.

``check_sample`` is the single code path for validity: ``gnv2 data check`` reports its problems and
the training dataset skips the samples that have any, so what check calls clean is what trains.
"""

import os
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional, Tuple

import numpy as np
from tqdm import tqdm

from gnv2.datasets.config import SPLITS, label_path_for
from gnv2.datasets.imageio import ImageDecodeError, read_image
from gnv2.datasets.labels import Problem, parse_label_text
from gnv2.utils.checks import check_count

# Files that labelling tools write beside labels and that are not labels.
NOT_LABELS = frozenset({"classes.txt", "predefined_classes.txt"})


@dataclass
class SampleRecord:
    """What the checker learned about one image: its size, its boxes, and what is wrong with it."""

    image: str
    label: Optional[str]  # None when the image has no label file (a background image)
    shape: Optional[Tuple[int, int]]  # (h, w) after EXIF orientation; None when unreadable
    rows: np.ndarray  # (N, 5) float64 [cls, x1, y1, x2, y2] normalized
    problems: List[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def background(self) -> bool:
        return self.ok and len(self.rows) == 0


def _check_image(path: Path):
    try:
        image = read_image(path, check_complete=True)
    except ImageDecodeError as e:
        return None, Problem(str(path), None, str(e))
    return image.shape[:2], None


def _check_label(path: Path, nc: int):
    try:
        data = path.read_bytes()
        text = data.decode("utf-8")
    except OSError as e:
        return np.zeros((0, 5), np.float64), [Problem(str(path), None, f"cannot read label: {e.strerror}")]
    except UnicodeDecodeError as e:  # the line and the byte, as gnv2.utils.yaml_io says it for YAML files
        line, byte = data.count(b"\n", 0, e.start) + 1, data[e.start]
        return np.zeros((0, 5), np.float64), [Problem(str(path), line, f"not UTF-8 text (byte 0x{byte:02x})")]
    return parse_label_text(text, nc, str(path))


def check_sample(image, nc: int, label=None) -> SampleRecord:
    """Decode the image completely and parse its label (found by ``label_path_for`` unless given)."""
    image = Path(image)
    label = Path(label) if label is not None else label_path_for(image)
    shape, image_problem = _check_image(image)
    problems = [image_problem] if image_problem else []
    rows = np.zeros((0, 5), np.float64)
    has_label = label.is_file()
    if has_label:  # an empty label file means "no objects", as YOLO tools write it
        rows, label_problems = _check_label(label, nc)
        problems += label_problems
    elif label.is_dir():  # not "no label": the image would silently train as a background
        problems.append(Problem(str(label), None, "label path is a folder, not a label file"))
        has_label = True
    return SampleRecord(str(image), str(label) if has_label else None, shape, rows, problems)


def check_samples(images, nc: int, workers: Optional[int] = None, desc="checking"):
    """``check_sample`` over many images in threads (decoding releases the GIL)."""
    images = list(images)
    workers = workers or min(8, os.cpu_count() or 1)
    if workers <= 1 or len(images) < 2:
        return [check_sample(p, nc) for p in tqdm(images, desc=desc, leave=False, disable=len(images) < 50)]
    with ThreadPoolExecutor(workers) as pool:
        it = pool.map(lambda p: check_sample(p, nc), images)
        return list(tqdm(it, total=len(images), desc=desc, leave=False, disable=len(images) < 50))


def orphan_labels(records):
    """Label files in the label folders in use whose image is not in the dataset."""
    used = {r.label for r in records if r.label}
    folders = {label_path_for(Path(r.image)).parent for r in records}
    orphans = []
    for folder in sorted(folders):
        if not folder.is_dir():
            continue
        for txt in sorted(folder.glob("*.txt")):
            if str(txt) not in used and txt.name not in NOT_LABELS and txt.is_file():
                orphans.append(Problem(str(txt), None, "label without image"))
    return orphans


@dataclass
class CheckReport:
    images: int
    labels: int
    boxes: int
    backgrounds: int
    per_class: dict
    problems: List[Problem]
    splits: dict

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_dict(self):
        return {"images": self.images, "labels": self.labels, "boxes": self.boxes,
                "backgrounds": self.backgrounds, "per_class": self.per_class, "splits": self.splits,
                "problems": [p.to_dict() for p in self.problems]}


def _split_leaks(cfg):
    """Val/test images that are also train images: they would be scored on what was trained on."""
    train = set(cfg.get("train") or [])
    return [Problem(str(p), None, f"listed in both train and {split}")
            for split in SPLITS[1:] for p in (cfg.get(split) or []) if p in train]


def check_dataset(cfg: dict, workers: Optional[int] = None) -> CheckReport:
    """Check every split of a loaded data config (see ``load_data_config``)."""
    if workers is not None:
        check_count(workers, "workers", 0)
    split_images = {s: cfg[s] for s in SPLITS if cfg.get(s)}
    unique = sorted({p for images in split_images.values() for p in images})
    records = check_samples(unique, cfg["nc"], workers)
    problems = [p for r in records for p in r.problems] + orphan_labels(records) + _split_leaks(cfg)
    counts = Counter()
    for r in records:
        if r.ok:
            counts.update(r.rows[:, 0].astype(int).tolist())
    names = cfg["names"]
    return CheckReport(
        images=len(records),
        labels=sum(r.label is not None for r in records),
        boxes=int(sum(counts.values())),
        backgrounds=sum(r.background for r in records),
        per_class={names[i]: counts.get(i, 0) for i in range(len(names))},
        problems=sorted(problems, key=lambda p: (p.file, p.line or 0)),
        splits={s: len(v) for s, v in split_images.items()},
    )
