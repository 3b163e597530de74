"""What ``gnv2 predict`` says as it goes and the YOLO label files of ``save_txt``.

A line per image or frame, as reference users read it: which one of how many, its size, what was found
per class and the model's time (``image 2/3 barn/b.jpg: 640x480, 2 person, 1 cow, 12.3 ms``), then one
line of mean milliseconds per image for preprocess, inference and postprocess (``Detector.speed``).
``Report`` does both for a run, and writes the labels.
"""

from collections import Counter
from pathlib import Path

import numpy as np

from gnv2.runtime.detector import SPEED_KEYS
from gnv2.utils.fileio import atomic_write_text


def found_text(detections):
    """``2 person, 1 cow`` in class-index order; ``no detections`` when there is none."""
    counts = Counter(int(c) for c in detections.classes)
    return ", ".join(f"{counts[c]} {detections.names[c]}" for c in sorted(counts)) or "no detections"


def frame_line(what, shape, detections, speed):
    """``what: WxH, found, N ms``: one image or frame (``what`` says which one, e.g. ``image 1/3 a.jpg``)."""
    h, w = shape[:2]
    return f"{what}: {w}x{h}, {found_text(detections)}, {speed.get('inference', 0.0):.1f} ms"


class SpeedLog:
    """Each frame's ``Detector.speed`` summed, for the closing line of mean ms per image."""

    def __init__(self):
        self.total, self.frames = dict.fromkeys(SPEED_KEYS, 0.0), 0

    def add(self, speed):
        for k in SPEED_KEYS:
            self.total[k] += speed.get(k, 0.0)
        self.frames += 1

    def line(self, imgsz):
        """``speed: 1.2 ms preprocess, 12.3 ms inference, 0.8 ms postprocess per image at 320x320``."""
        n = max(self.frames, 1)
        parts = ", ".join(f"{self.total[k] / n:.1f} ms {k}" for k in SPEED_KEYS)
        return f"speed: {parts} per image at {imgsz}x{imgsz}"


def yolo_label_text(detections, shape, save_conf=False):
    """YOLO label lines ``class cx cy w h`` (``conf`` last with ``save_conf``), centre and size as fractions of
    the frame's width and height; one line per detection, empty text for none."""
    h, w = shape[:2]
    boxes = np.asarray(detections.boxes, np.float64).reshape(-1, 4)
    xywh = np.stack([(boxes[:, 0] + boxes[:, 2]) / 2 / w, (boxes[:, 1] + boxes[:, 3]) / 2 / h,
                     (boxes[:, 2] - boxes[:, 0]) / w, (boxes[:, 3] - boxes[:, 1]) / h], 1)
    lines = []
    for cls, row, score in zip(detections.classes, xywh, detections.scores):
        values = list(row) + ([float(score)] if save_conf else [])
        lines.append(" ".join([str(int(cls))] + [f"{v:.6g}" for v in values]))
    return "".join(line + "\n" for line in lines)


class Report:
    """What a predict run says and writes beside its pictures: a line per frame through ``echo`` (None:
    silent), the speed line at the end (``close``), and with ``save_txt`` a YOLO label file per frame in
    ``out/labels`` (an empty file for a frame without detections: it was looked at)."""

    def __init__(self, out, echo=None, save_txt=False, save_conf=False):
        self.labels = Path(out) / "labels" if save_txt else None
        self.echo, self.save_conf, self.speed = echo, bool(save_conf), SpeedLog()

    def frame(self, what, stem, shape, detections, speed):
        self.speed.add(speed)
        if self.echo is not None:
            self.echo(frame_line(what, shape, detections, speed))
        if self.labels is not None:
            atomic_write_text(self.labels / f"{stem}.txt", yolo_label_text(detections, shape, self.save_conf))

    def close(self, imgsz):
        if self.echo is not None and self.speed.frames:
            self.echo(self.speed.line(imgsz))
