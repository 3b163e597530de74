"""What ``gnv2 predict`` does: run a Detector over an image, a folder or a video, save what it saw.

Each image gets an annotated copy and a JSON file of its detections (frame pixels); a video gets an
annotated video and one JSON file with the detections of every frame.
"""

import itertools
import json
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from gnv2.datasets.config import IMAGE_SUFFIXES, images_in
from gnv2.datasets.imageio import read_bgr
from gnv2.utils.errors import DataError, UserError
from gnv2.utils.fileio import atomic_write_text

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v")


def colour(cls):
    """A stable, distinct BGR colour per class index."""
    rng = np.random.default_rng(int(cls) * 7919 + 17)
    return tuple(int(c) for c in rng.integers(64, 256, size=3))


def annotate(frame, detections):
    """A copy of ``frame`` with each box, class name and score drawn."""
    img = frame.copy()
    thick = max(1, round(sum(img.shape[:2]) / 600))
    for box, score, cls in zip(detections.boxes, detections.scores, detections.classes):
        x1, y1, x2, y2 = (int(round(v)) for v in box)
        c = colour(cls)
        cv2.rectangle(img, (x1, y1), (x2, y2), c, thick, cv2.LINE_AA)
        label = f"{detections.names[int(cls)]} {score:.2f}"
        (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.4 * thick, max(1, thick - 1))
        top = max(y1 - th - base, 0)
        cv2.rectangle(img, (x1, top), (x1 + tw, top + th + base), c, -1)
        cv2.putText(img, label, (x1, top + th), cv2.FONT_HERSHEY_SIMPLEX, 0.4 * thick, (0, 0, 0),
                    max(1, thick - 1), cv2.LINE_AA)
    return img


def detections_record(name, shape, detections):
    return {"image": str(name), "height": int(shape[0]), "width": int(shape[1]),
            "detections": detections.to_list()}


def predict_images(detector, paths, out):
    """Annotated image + ``<stem>.json`` per path into ``out``; returns the records."""
    records = []
    for path in tqdm(paths, desc="predict", leave=False):
        frame = read_bgr(path)
        dets = detector(frame)
        cv2.imwrite(str(out / f"{path.stem}.jpg"), annotate(frame, dets))
        record = detections_record(path.name, frame.shape, dets)
        atomic_write_text(out / f"{path.stem}.json", json.dumps(record, indent=1) + "\n")
        records.append(record)
    return records


def predict_video(detector, path, out):
    """Annotated ``<stem>.mp4`` and ``<stem>.json`` (one record per frame) into ``out``."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise DataError(f"{path}: not a readable video")
    fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
    total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or None
    writer, records = None, []
    try:
        for i in tqdm(range(total) if total else itertools.count(), desc="predict", leave=False):
            ok, frame = cap.read()
            if not ok:
                break
            dets = detector(frame)
            if writer is None:
                h, w = frame.shape[:2]
                writer = cv2.VideoWriter(str(out / f"{path.stem}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
            writer.write(annotate(frame, dets))
            records.append(detections_record(f"{path.name}#{i}", frame.shape, dets))
    finally:
        cap.release()
        if writer is not None:
            writer.release()
    atomic_write_text(out / f"{path.stem}.json", json.dumps(records, indent=1) + "\n")
    return records


def predict_source(detector, source, out):
    """Dispatch on ``source``: an image file, a folder of images, or a video file."""
    source, out = Path(source), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if source.is_dir():
        paths = images_in(source)
        if not paths:
            raise DataError(f"{source}: no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in this folder")
        return predict_images(detector, paths, out)
    if not source.is_file():
        raise UserError(f"--source {source}: no such file or folder")
    if source.suffix.lower() in VIDEO_SUFFIXES:
        return predict_video(detector, source, out)
    if source.suffix.lower() in IMAGE_SUFFIXES:
        return predict_images(detector, [source], out)
    raise UserError(f"--source {source}: not an image ({', '.join(sorted(IMAGE_SUFFIXES))}) or video "
                    f"({', '.join(VIDEO_SUFFIXES)})")
