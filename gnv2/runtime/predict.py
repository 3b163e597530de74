"""What ``gnv2 predict`` does: run a Detector over an image, a folder, a video or a live source, save what it saw.

Each image gets an annotated copy and a JSON file of its detections (frame pixels); a video gets an
annotated video and one JSON file with the detections of every frame; a live source (camera, URL,
GStreamer pipeline: ``sources``) an annotated video and a JSON-lines file, a line per frame as it comes.
"""

import json
import logging
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from gnv2.datasets.imageio import ImageDecodeError, read_image
from gnv2.runtime.detector import Detector
from gnv2.runtime.features import KeypointFilter, draw_keypoints, shade_mask
from gnv2.runtime.sources import FrameReader
from gnv2.utils.checks import check_count, check_out_dir
from gnv2.utils.errors import DataError
from gnv2.utils.fileio import atomic_write_text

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


class StreamInterrupted(KeyboardInterrupt):
    """Ctrl-C during a video or live source: its files were closed with every finished frame in them;
    ``records`` holds those frames' records (still a KeyboardInterrupt, so an API caller's Ctrl-C stops)."""

    def __init__(self, records):
        super().__init__(f"interrupted after {len(records)} frame(s)")
        self.records = records


class JsonLines:
    """A live source's records, one line each, flushed as written: a run stopped at any moment (Ctrl-C,
    a kill, a power cut) leaves a file whose every line is a finished frame."""

    def __init__(self, path):
        self.file = open(path, "w")

    def add(self, record):
        self.file.write(json.dumps(record) + "\n")
        self.file.flush()

    def close(self):
        self.file.close()


class JsonList:
    """A video file's records as one JSON list, written atomically when it ends or is interrupted."""

    def __init__(self, path):
        self.path, self.records = path, []

    def add(self, record):
        self.records.append(record)

    def close(self):
        atomic_write_text(self.path, json.dumps(self.records, indent=1) + "\n")


def predict_stream(detector, reader, out, features=None, max_frames=None):
    """Annotated ``<stem>.mp4`` and a record per frame of a video or live source (a FrameReader) into
    ``out``: a video's as ``<stem>.json`` (a list), a live source's as ``<stem>.jsonl`` (a line per frame).

    Frames are handled as they come; Ctrl-C closes the video and the records (so both stay readable)
    and raises StreamInterrupted with the records so far.
    """
    source = reader.source
    sink = JsonLines(out / f"{source.stem}.jsonl") if source.live else JsonList(out / f"{source.stem}.json")
    total = min([n for n in (reader.total, max_frames) if n], default=None)
    writer, records, interrupted = None, [], False
    bar = tqdm(desc="predict", unit="frame", total=total, leave=False)
    try:
        for result in detector.stream(reader, max_frames=max_frames):
            frame, dets = result.frame, result.detections
            split = features(frame, dets) if features else None
            if writer is None:
                h, w = frame.shape[:2]
                writer = cv2.VideoWriter(str(out / f"{source.stem}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), reader.fps,
                                         (w, h))
            writer.write(annotate(frame, dets, split))
            record = dict(detections_record(result.name, frame.shape, dets, split), frame=result.index,
                          time=round(result.time, 3))
            sink.add(record)
            records.append(record)
            bar.update()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        if writer is not None:
            writer.release()
        sink.close()
    if interrupted:
        raise StreamInterrupted(records)
    return records


def stream_fps(records):
    """Frames per second between the first and the last record of a stream (None under two frames)."""
    times = [r["time"] for r in records if "time" in r]
    span = times[-1] - times[0] if len(times) > 1 else 0.0
    return (len(times) - 1) / span if span > 0 else None


def predict_source(detector, source, out, features=None, max_frames=None, reconnect=5):
    """Dispatch on ``source`` (anything sources.classify_source takes, or a FrameReader): images and
    folders per image, videos and live sources per frame; ``features`` (a KeypointFilter) adds the
    kept/dropped keypoints to each picture and record; ``max_frames`` stops after that many frames.

    The source (a live one is opened here) and ``out`` are checked before anything is written, so a
    refused call leaves no folder.
    """
    reader = source if isinstance(source, FrameReader) else FrameReader(source, reconnect=reconnect)
    max_frames = None if max_frames is None else check_count(max_frames, "max_frames", 1)
    out = check_out_dir(out)
    if reader.source.kind in ("image", "folder"):
        paths = list(reader.source.paths[:max_frames])
        return predict_images(detector, paths, out, skip_unreadable=reader.source.kind == "folder", features=features)
    with reader:
        out.mkdir(parents=True, exist_ok=True)
        return predict_stream(detector, reader, out, features, max_frames)


def predict(weights, source, out="runs/predict", conf=None, iou=0.7, max_det=300, threads=None, imgsz=None,
            features=None, nfeatures=1000, max_frames=None, reconnect=5):
    """What ``gnv2 predict`` does: check the source and ``out``, load ``weights`` once, run, save; the records.

    ``features="orb"`` splits each frame's ORB keypoints (``nfeatures`` of them) by the dynamic mask;
    ``reconnect`` bounds the reopening tries of a live source that drops (0: none). The records are also
    returned, so a days-long live run grows by one small record a frame: a robot loops ``Detector.stream``.
    """
    reader = FrameReader(source, reconnect=reconnect)
    if max_frames is not None:
        check_count(max_frames, "max_frames", 1)
    check_out_dir(out)
    detector = Detector(weights, conf=conf, iou=iou, max_det=max_det, threads=threads, imgsz=imgsz)
    splitter = KeypointFilter(detector.names, features, nfeatures) if features else None
    return predict_source(detector, reader, out, splitter, max_frames)
