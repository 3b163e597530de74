"""What ``gnv2 predict`` does: run a Detector over an image, a folder, a video or a live source, save what it saw.

Each image gets an annotated copy and a JSON file of its detections (frame pixels); a video gets an
annotated video and one JSON file with the detections of every frame; a live source (camera, URL,
GStreamer pipeline: ``sources``) an annotated video and a JSON-lines file, a line per frame as it comes.

Nothing is ever written into or over the inputs (``--out`` may not be, or lie inside, the source
folder). Images and JSON are encoded in memory and written atomically, so a kill leaves no half file
under its final name; the video is written as ``<stem>.part.mp4`` and renamed when it is closed; the
JSON-lines file is flushed per record. OpenCV never gets a path to write images to (encode + Python
I/O), so a file name that is not valid UTF-8 cannot crash it: its bytes are written as ``%XX``.
"""

import json
import logging
import os
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from gnv2.datasets.imageio import ImageDecodeError, encode_image, read_image
from gnv2.runtime.detector import Detector
from gnv2.runtime.features import KeypointFilter, draw_keypoints, shade_mask
from gnv2.runtime.formats import precision_line
from gnv2.runtime.predict_text import Report
from gnv2.runtime.sources import FrameReader
from gnv2.utils.checks import check_count, check_out_dir, check_out_not_in_sources
from gnv2.utils.errors import DataError, UserError, WriteError
from gnv2.utils.fileio import (atomic_write_bytes, atomic_write_text, make_dirs, next_run_dir, output_stems,
                               safe_name)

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
        cv2.rectangle(img, (x1, y1), (x2, y2), colour(cls), thick, cv2.LINE_AA)
        draw_label(img, (x1, y1), f"{detections.names[int(cls)]} {score:.2f}", colour(cls), thick)
    return img if features is None else draw_keypoints(img, features)


def draw_label(img, corner, label, c, thick):
    """``label`` in black on a ``c`` box just above the (x1, y1) ``corner`` of a box (inside the frame)."""
    x1, y1 = corner
    (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.4 * thick, max(1, thick - 1))
    top = max(y1 - th - base, 0)
    cv2.rectangle(img, (x1, top), (x1 + tw, top + th + base), c, -1)
    cv2.putText(img, label, (x1, top + th), cv2.FONT_HERSHEY_SIMPLEX, 0.4 * thick, (0, 0, 0),
                max(1, thick - 1), cv2.LINE_AA)


def detections_record(name, shape, detections, features=None):
    record = {"image": str(name), "height": int(shape[0]), "width": int(shape[1]),
              "detections": detections.to_list()}
    return record if features is None else dict(record, features=features.to_record())


def predict_images(detector, paths, out, skip_unreadable=False, features=None, root=None, report=None):
    """Annotated image + ``<stem>.json`` per path into ``out`` (names: ``output_stems``); the records.

    With ``skip_unreadable`` (a folder of frames) a frame that cannot be decoded is skipped with one
    warning line, as training and validation skip it; a single image that cannot be read is an error.
    ``report`` (a predict_text.Report) hears of each image (a line, a label file).
    """
    records, report = [], report or Report(out)
    stems = dict(zip(paths, output_stems(paths, root)))
    quiet = len(paths) < 2 or report.echo is not None  # the lines are the progress
    for i, path in enumerate(tqdm(paths, desc="predict", leave=False, disable=quiet)):
        try:
            frame = read_image(path)
        except ImageDecodeError as e:
            if not skip_unreadable:
                raise DataError(f"{path}: {e}") from None
            LOG.warning("skipping %s: %s", path, e)
            continue
        dets = detector(frame)
        report.frame(f"image {i + 1}/{len(paths)} {safe_name(path)}", stems[path], frame.shape, dets, detector.speed)
        split = features(frame, dets) if features else None
        atomic_write_bytes(out / f"{stems[path]}.jpg", encode_image(annotate(frame, dets, split)))
        record = detections_record(safe_name(path.name), frame.shape, dets, split)
        atomic_write_text(out / f"{stems[path]}.json", json.dumps(record, indent=1) + "\n")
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
        self.path = path
        try:
            self.file = open(path, "w", encoding="utf-8")
        except OSError as e:
            raise WriteError(path, e) from None

    def add(self, record):
        try:
            self.file.write(json.dumps(record) + "\n")
            self.file.flush()
        except OSError as e:
            raise WriteError(self.path, e) from None

    def close(self):
        try:
            self.file.close()
        except OSError as e:
            raise WriteError(self.path, e) from None


class JsonList:
    """A video file's records as one JSON list, written atomically when it ends or is interrupted."""

    def __init__(self, path):
        self.path, self.records = path, []

    def add(self, record):
        self.records.append(record)

    def close(self):
        atomic_write_text(self.path, json.dumps(self.records, indent=1) + "\n")


class VideoFile:
    """An annotated video written as ``<stem>.part.mp4`` (OpenCV picks the container by the suffix) and
    renamed to ``<stem>.mp4`` on close once its frame count reads back whole: a kill or a full disk
    leaves the ``.part`` file, never a cut video under the final name."""

    def __init__(self, path, fps):
        self.path, self.part, self.fps = path, path.with_name(f"{path.stem}.part{path.suffix}"), fps
        self.writer, self.frames = None, 0
        try:
            os.fsencode(self.part).decode("utf-8")
        except UnicodeDecodeError:
            raise UserError(f"--out {safe_name(path.parent)}: OpenCV's video writer cannot take a folder whose "
                            "name is not valid UTF-8; choose another --out") from None

    def write(self, image):
        if self.writer is None:
            h, w = image.shape[:2]
            self.writer = cv2.VideoWriter(str(self.part), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self.writer.isOpened():
                raise WriteError(self.path, "OpenCV's video writer cannot open it (no mp4v encoder?)")
        self.writer.write(image)
        self.frames += 1

    def close(self):
        if self.writer is None:
            return
        self.writer.release()
        check = cv2.VideoCapture(str(self.part))
        frames = int(check.get(cv2.CAP_PROP_FRAME_COUNT)) if check.isOpened() else 0
        check.release()
        if frames != self.frames:
            raise WriteError(self.path, f"the video writer stopped after {frames} of {self.frames} frames "
                                        f"(disk full or a file-size limit?); {self.part.name} is what it wrote")
        try:
            os.replace(self.part, self.path)
        except OSError as e:
            raise WriteError(self.path, e) from None


def predict_stream(detector, reader, out, features=None, max_frames=None, report=None):
    """Annotated ``<stem>.mp4`` and a record per frame of a video or live source (a FrameReader) into
    ``out``: a video's as ``<stem>.json`` (a list), a live source's as ``<stem>.jsonl`` (a line per frame);
    ``report`` hears of each frame (a line, a label file ``<stem>_<frame>.txt``).

    Frames are handled as they come; Ctrl-C closes the video and the records (so both stay readable)
    and raises StreamInterrupted with the records so far.
    """
    source = reader.source
    stem = safe_name(source.stem)
    video = VideoFile(out / f"{stem}.mp4", reader.out_fps)
    sink = JsonLines(out / f"{stem}.jsonl") if source.live else JsonList(out / f"{stem}.json")
    report, total = report or Report(out), stream_total(reader, max_frames)

    def render(result):
        frame, dets = result.frame, result.detections
        which = f"frame {result.index + 1}/{total}" if total else f"frame {result.index + 1}"
        report.frame(f"{which} {result.name}", f"{stem}_{result.index}", frame.shape, dets, detector.speed)
        split = features(frame, dets) if features else None
        record = dict(detections_record(result.name, frame.shape, dets, split), frame=result.index,
                      time=round(result.time, 3))
        return annotate(frame, dets, split), record

    return write_stream(detector.stream(reader, max_frames=max_frames), render, video, sink, total,
                        bar=report.echo is None)


def stream_total(reader, max_frames):
    """The frames a progress bar expects: the file's count, ``max_frames``, the smaller; None for neither."""
    return min([n for n in (reader.kept_total, max_frames) if n], default=None)


def write_stream(results, render, video, sink, total=None, desc="predict", bar=True):
    """``render(result) -> (image, record)`` for each result as it comes: the image into ``video``, the
    record into ``sink``; returns the records. Ctrl-C closes the video and the records (so both stay
    readable) and raises StreamInterrupted with the records so far. ``bar``: a progress bar."""
    records, interrupted = [], False
    bar = tqdm(desc=desc, unit="frame", total=total, leave=False, disable=not bar)
    try:
        for result in results:
            image, record = render(result)
            video.write(image)
            sink.add(record)
            records.append(record)
            bar.update()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        try:
            video.close()
        finally:
            sink.close()
    if interrupted:
        raise StreamInterrupted(records)
    return records


def stream_fps(records):
    """Frames per second between the first and the last record of a stream (None under two frames)."""
    times = [r["time"] for r in records if "time" in r]
    span = times[-1] - times[0] if len(times) > 1 else 0.0
    return (len(times) - 1) / span if span > 0 else None


def predict_source(detector, source, out, features=None, max_frames=None, reconnect=5, report=None):
    """Dispatch on ``source`` (anything sources.classify_source takes, or a FrameReader): images and
    folders per image, videos and live sources per frame; ``features`` (a KeypointFilter) adds the
    kept/dropped keypoints to each picture and record; ``max_frames`` stops after that many frames;
    ``report`` (a predict_text.Report for ``out``) prints a line per frame and writes ``save_txt`` labels.

    The source (a live one is opened here) and ``out`` are checked before anything is written, so a
    refused call leaves no folder.
    """
    reader = source if isinstance(source, FrameReader) else FrameReader(source, reconnect=reconnect)
    max_frames = None if max_frames is None else check_count(max_frames, "max_frames", 1)
    out = check_out(reader.source, out)
    if reader.source.kind in ("image", "folder"):
        paths = [path for _, path in reader.kept_images()[:max_frames]]
        folder = Path(reader.source.given) if reader.source.kind == "folder" else None
        return predict_images(detector, paths, out, skip_unreadable=folder is not None, features=features,
                              root=folder, report=report)
    with reader:
        make_dirs(out)
        return predict_stream(detector, reader, out, features, max_frames, report)


def check_out(source, out) -> Path:
    """``out`` as a writable folder that is not the source folder (nor inside it) and, for a single
    image or video, not the folder that file is in (its outputs could take the input's own name)."""
    out = check_out_dir(out)
    if source.kind == "folder":
        check_out_not_in_sources(out, [source.given])
    elif source.kind in ("image", "video"):
        check_out_not_in_sources(out, [Path(source.paths[0]).parent], inside=False)
    return out


def predict(weights, source, out=None, conf=None, iou=None, max_det=None, threads=None, imgsz=None,
            features=None, nfeatures=1000, max_frames=None, reconnect=5, credentials=None, log=None,
            classes=None, agnostic=False, device=None, half=False, save_txt=False, save_conf=False,
            project="runs/predict", name="exp", exist_ok=False, echo=None, precision=None, vid_stride=1):
    """What ``gnv2 predict`` does: check the source and the output folder, load ``weights`` once, run, save;
    the records.

    The output folder is ``out`` when given, else a new ``project/name`` per run (``exp``, ``exp2``, ...;
    ``exist_ok`` reuses ``name``: train's rule, ``next_run_dir``). ``classes`` (names or indices) keeps
    those detections, ``agnostic`` suppresses across classes, ``device`` / ``half`` place a .pt
    (``Detector``); ``save_txt`` writes YOLO labels to ``OUT/labels`` (``save_conf``: with the score);
    ``echo`` (e.g. ``print``) gets a line per image or frame and the closing speed line.
    ``features="orb"`` splits each frame's ORB keypoints (``nfeatures`` of them) by the dynamic mask;
    ``reconnect`` bounds the reopening tries of a live source that drops (0: none); ``credentials`` and
    ``log`` are FrameReader's (a URL's user:password kept apart; OpenCV's and FFmpeg's lines), as is ``vid_stride``
    (every N-th frame or image of the source; an annotated video at fps / N). The records are also
    returned, so a days-long live run grows by one small record a frame: a robot loops ``Detector.stream``.
    """
    out = predict_folder(out, project, name, exist_ok)
    reader = FrameReader(source, reconnect=reconnect, credentials=credentials, log=log, vid_stride=vid_stride)
    if max_frames is not None:
        check_count(max_frames, "max_frames", 1)
    check_out(reader.source, out)
    detector = Detector(weights, conf=conf, iou=iou, max_det=max_det, threads=threads, imgsz=imgsz, classes=classes,
                        agnostic=agnostic, device=device, half=half, precision=precision)
    if echo and precision_line(weights, detector.precision):
        echo(precision_line(weights, detector.precision))  # chosen from the CPU's flags: say which
    splitter = KeypointFilter(detector.names, features, nfeatures) if features else None
    report = Report(out, echo, save_txt, save_conf)
    try:
        return predict_source(detector, reader, out, splitter, max_frames, report=report)
    finally:
        report.close(detector.imgsz)


def predict_folder(out=None, project="runs/predict", name="exp", exist_ok=False) -> Path:
    """``out`` when given, else ``project/name`` made new for this run (``next_run_dir``, train's rule)."""
    if out is not None:
        return Path(out)
    if not str(name).strip() or Path(str(name)).name != str(name):
        raise UserError(f"--name {name!r}: a run folder's name, without '/' (the folder goes under --project)")
    return next_run_dir(project, name, exist_ok)
