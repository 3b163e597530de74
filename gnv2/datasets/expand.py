"""`gnv2 augment`: the paper's offline expansion of a train split, done so that val stays clean.

The split is made first, by source image, and only train is expanded: every train image yields
itself plus ``factor - 1`` augmented copies whose op cycles through translate, mirror, crop, noise,
brightness (starting one op further for each source, so all five are used equally); val and test
are copied byte for byte. Splitting after augmenting, as the paper describes, would put copies of
val images into train and inflate val scores. ``manifest.csv`` names source, op and seed of every
train output, which is enough to regenerate it.
"""

import csv
import io
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gnv2.augment.offline import DEFAULT_MIN_VISIBILITY, OFFLINE_OPS, apply_offline_op
from gnv2.datasets.check import check_samples
from gnv2.datasets.config import label_path_for, load_data_config
from gnv2.datasets.imageio import encode_image, read_image
from gnv2.datasets.labels import format_label_lines, pixel_to_normalized
from gnv2.datasets.yolo_writer import LOG, data_yaml_text, holdout, require_empty_out
from gnv2.utils.checks import check_count
from gnv2.utils.errors import UserError
from gnv2.utils.fileio import atomic_copy, atomic_write_bytes, atomic_write_text, output_stems


def split_sources(cfg, val_fraction, seed):
    """(train, val) source images: the data.yaml's own split, or a seeded hold-out of ``val_fraction``."""
    train, val = list(cfg["train"]), list(cfg["val"] or [])
    if val and set(val) == set(train):
        LOG.warning("%s: val is the same as train; treating it as no val split", cfg["yaml_file"])
        val = []
    if val and val_fraction:
        raise UserError(f"{cfg['yaml_file']} already has a val split; drop --val-fraction")
    if val:
        leaked = set(train) & set(val)
        if leaked:
            LOG.warning("%d images are in both train and val; they stay in val only", len(leaked))
        return [p for p in train if p not in leaked], val
    held = holdout(len(train), 0.2 if val_fraction is None else val_fraction, seed)
    return [p for i, p in enumerate(train) if i not in held], [p for i, p in enumerate(train) if i in held]


def plan_outputs(n_sources: int, factor: int, seed: int):
    """[(source_index, op, seed)]: op "original" first, then the five ops in rotation."""
    plan = []
    for i in range(n_sources):
        plan.append((i, "original", 0))
        for k in range(1, factor):
            op = OFFLINE_OPS[(i + k - 1) % len(OFFLINE_OPS)]
            op_seed = int(np.random.SeedSequence([seed, i, k]).generate_state(1)[0])
            plan.append((i, op, op_seed))
    return plan


def _copy_split(images, out: Path, split: str):
    """Copy images and their labels byte for byte (a background image gets no label file, as before)."""
    for image, stem in zip(images, output_stems(images)):
        atomic_copy(image, out / "images" / split / f"{stem}{image.suffix}")
        label = label_path_for(image)
        if label.is_file():
            atomic_copy(label, out / "labels" / split / f"{stem}.txt")


def _write_output(record, stem, op, op_seed, out, min_visibility):
    """Write one train output; returns its image path relative to ``out``."""
    src = Path(record.image)
    name = stem if op == "original" else f"{stem}_{op}"
    image_dst = out / "images" / "train" / f"{name}{src.suffix}"
    label_dst = out / "labels" / "train" / f"{name}.txt"
    if op == "original":
        atomic_copy(src, image_dst)
        classes, boxes = record.rows[:, 0], record.rows[:, 1:]
    else:
        image = read_image(src)
        h, w = image.shape[:2]
        px = record.rows[:, 1:] * np.array([w, h, w, h], np.float32)
        image, px, classes = apply_offline_op(op, image, px, record.rows[:, 0], op_seed, min_visibility)
        atomic_write_bytes(image_dst, encode_image(image, src.suffix if src.suffix.lower() == ".png" else ".jpg"))
        boxes = pixel_to_normalized(px, image.shape[1], image.shape[0])
    atomic_write_text(label_dst, format_label_lines(classes, boxes))
    return image_dst.relative_to(out).as_posix()


def expand_dataset(data, out, factor: int = 5, seed: int = 0, val_fraction=None,
                   min_visibility: float = DEFAULT_MIN_VISIBILITY, workers: int = 4) -> dict:
    """Split first, expand train ``factor`` times, copy val/test untouched; returns a summary dict."""
    if factor < 1:
        raise UserError(f"--factor must be at least 1 (got {factor})")
    check_count(workers, "workers", 0)
    cfg = load_data_config(data)
    out = Path(out)
    images = [*cfg["train"], *(cfg["val"] or []), *(cfg.get("test") or [])]
    require_empty_out(out, sources={cfg["path"], *(Path(p).parent for p in images), *(label_path_for(p).parent
                                                                                         for p in images)})
    train, val = split_sources(cfg, val_fraction, seed)
    records = check_samples(train, cfg["nc"], desc="checking train")
    bad = [r for r in records if not r.ok]
    for r in bad:
        LOG.warning("skipping %s: %s", r.image, r.problems[0])
    records = [r for r in records if r.ok]
    stems = output_stems([Path(r.image) for r in records])
    plan = plan_outputs(len(records), factor, seed)

    def run(step):
        i, op, op_seed = step
        return _write_output(records[i], stems[i], op, op_seed, out, min_visibility)

    with ThreadPoolExecutor(max(1, workers)) as pool:
        outputs = list(tqdm(pool.map(run, plan), total=len(plan), desc="augment", leave=False))
    _copy_split(val, out, "val")
    if cfg.get("test"):
        _copy_split(cfg["test"], out, "test")
    splits = ["train"] + (["val"] if val else []) + (["test"] if cfg.get("test") else [])
    atomic_write_text(out / "data.yaml", data_yaml_text(cfg["names"], splits))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["output", "source", "op", "seed"])
    for path, (i, op, op_seed) in zip(outputs, plan):
        writer.writerow([path, records[i].image, op, op_seed])
    atomic_write_text(out / "manifest.csv", buf.getvalue())
    return {"data": str(out / "data.yaml"), "manifest": str(out / "manifest.csv"), "train_sources": len(records),
            "train_images": len(outputs), "val_images": len(val), "skipped": [(r.image, str(r.problems[0])) for r in bad]}
