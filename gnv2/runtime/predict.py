"""What ``gnv2 predict`` does: run a Detector over an image, a folder or a video, save what it saw.

Each image gets an annotated copy and a JSON file of its detections (frame pixels); a video gets an
annotated video and one JSON file with the detections of every frame.
"""

import itertools
import json
import logging
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from gnv2.datasets.config import IMAGE_SUFFIXES, images_in
from gnv2.datasets.imageio import ImageDecodeError, read_image
from gnv2.runtime.detector import Detector
from gnv2.runtime.features import KeypointFilter, draw_keypoints, shade_mask
from gnv2.utils.checks import check_out_dir
from gnv2.utils.errors import DataError, UserError
from gnv2.utils.fileio import atomic_write_text

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v")
LOG = logging.getLogger("gnv2.runtime")


def colour(cls):
    """A stable, distinct BGR colour per class index."""
    rng = np.random.default_rng(int(cls) * 7919 + 17)
    return tuple(int(c) for c in rng.integers(64, 256, size=3))


def annotate(frame, detections, features=None):
    """A copy of ``frame`` with each box, class name and score drawn; with ``features`` (a KeypointSplit)
    also the rejected region tinted and the keypoints, kept green and dropped red."""
    img = frame.copy() if features is None else shade_mask(frame.copy(), features.mask)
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
    return img if features is None else draw_keypoints(img, features)


def detections_record(name, shape, detections, features=None):
    record = {"image": str(name), "height": int(shape[0]), "width": int(shape[1]),
              "detections": detections.to_list()}
    return record if features is None else dict(record, features=features.to_record())


def predict_images(detector, paths, out, skip_unreadable=False, features=None):
    """Annotated image + ``<stem>.json`` per path into ``out``; returns the records.

    With ``skip_unreadable`` (a folder of frames) a frame that cannot be decoded is skipped with one
    warning line, as training and validation skip it; a single image that cannot be read is an error.
    """
    records = []
    for path in tqdm(paths, desc="predict", leave=False, disable=len(paths) < 2):
        try:
            frame = read_image(path)
        except ImageDecodeError as e:
            if not skip_unreadable:
                raise DataError(f"{path}: {e}") from None
            LOG.warning("skipping %s: %s", path, e)
            continue
        dets = detector(frame)
        split = features(frame, dets) if features else None
        out.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(out / f"{path.stem}.jpg"), annotate(frame, dets, split))
        record = detections_record(path.name, frame.shape, dets, split)
        atomic_write_text(out / f"{path.stem}.json", json.dumps(record, indent=1) + "\n")
        records.append(record)
    if not records:
        raise DataError(f"none of the {len(paths)} image(s) could be read (warnings above)")
    return records


def predict_video(detector, path, out, features=None):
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
            split = features(frame, dets) if features else None
            if writer is None:
                h, w = frame.shape[:2]
                writer = cv2.VideoWriter(str(out / f"{path.stem}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
            writer.write(annotate(frame, dets, split))
            records.append(detections_record(f"{path.name}#{i}", frame.shape, dets, split))
    finally:
        cap.release()
        if writer is not None:
            writer.release()
    atomic_write_text(out / f"{path.stem}.json", json.dumps(records, indent=1) + "\n")
    return records


def source_kind(source):
    """('folder', images) | ('video', [file]) | ('image', [file]) for ``source``, or the UserError that it is none."""
    source = Path(source)
    if source.is_dir():
        paths = images_in(source)
        if not paths:
            raise DataError(f"{source}: no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in this folder")
        return "folder", paths
    if not source.is_file():
        raise UserError(f"--source {source}: no such file or folder")
    if source.suffix.lower() in VIDEO_SUFFIXES:
        return "video", [source]
    if source.suffix.lower() in IMAGE_SUFFIXES:
        return "image", [source]
    raise UserError(f"--source {source}: not an image ({', '.join(sorted(IMAGE_SUFFIXES))}) or video "
                    f"({', '.join(VIDEO_SUFFIXES)})")


def predict_source(detector, source, out, features=None):
    """Dispatch on ``source``: an image file, a folder of images, or a video file; ``features`` (a
    KeypointFilter) adds the kept/dropped keypoints to each picture and record.

    The source and ``out`` are checked before anything is written, so a refused call leaves no folder.
    """
    kind, paths = source_kind(source)
    out = check_out_dir(out)
    if kind == "video":
        out.mkdir(parents=True, exist_ok=True)
        return predict_video(detector, paths[0], out, features)
    return predict_images(detector, paths, out, skip_unreadable=kind == "folder", features=features)


def predict(weights, source, out="runs/predict", conf=0.25, iou=0.7, max_det=300, threads=None, imgsz=None,
            features=None, nfeatures=1000):
    """What ``gnv2 predict`` does: check the source and ``out``, load ``weights`` once, run, save; the records.

    ``features="orb"`` splits each frame's ORB keypoints (``nfeatures`` of them) by the dynamic mask.
    """
    source_kind(source)
    check_out_dir(out)
    detector = Detector(weights, conf=conf, iou=iou, max_det=max_det, threads=threads, imgsz=imgsz)
    splitter = KeypointFilter(detector.names, features, nfeatures) if features else None
    return predict_source(detector, source, out, splitter)
