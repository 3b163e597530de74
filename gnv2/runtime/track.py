"""What ``gnv2 track`` does: track the detections of any ``--source``, save ids, boxes and masks per frame.

Every source is a sequence of frames here (an image or a folder of images too, in name order, timed at
25 FPS): the annotated ``<stem>.mp4`` (each box with its track id; a predicted box, whose detection dropped
out, dashed; the dynamic mask tinted) and ``<stem>.jsonl``, one record per frame, flushed as written, so a
run stopped at any moment leaves every finished frame readable. The tracker is ``tracker.ByteTracker``
through ``Detector.stream(..., track=True)``; its time is the frame index / fps for files, the monotonic
clock for live sources (``detector.frame_time``), so the buffer and the hold are seconds either way.
"""

import math
import numbers
from dataclasses import replace

import cv2

from gnv2.runtime.detector import DYNAMIC_CLASSES, Detector
from gnv2.runtime.features import shade_mask
from gnv2.runtime.predict import (JsonLines, VideoFile, check_out, colour, detections_record, draw_label,
                                  stream_total, write_stream)
from gnv2.runtime.sources import FrameReader
from gnv2.runtime.tracker import TrackerConfig
from gnv2.utils.checks import check_count, check_fraction, check_positive, flag
from gnv2.utils.errors import UserError
from gnv2.utils.fileio import make_dirs, safe_name

DASH = 6  # px: dash and gap of a predicted box's outline


def tracker_config(track_high=None, track_low=None, track_buffer=None, mask_hold=None):
    """TrackerConfig with the given settings (None keeps its default), refused with the flags' names."""
    base = TrackerConfig()
    high = base.high if track_high is None else check_fraction(track_high, "track_high")
    low = base.low if track_low is None else check_fraction(track_low, "track_low")
    buffer_s = base.buffer_s if track_buffer is None else check_positive(track_buffer, "track_buffer")
    hold_s = base.hold_s if mask_hold is None else check_seconds(mask_hold, "mask_hold")
    if low > high:
        raise UserError(f"--track-low {low:g} is above --track-high {high:g}: the second association stage takes "
                        "scores from low up to high; give --track-low <= --track-high")
    if hold_s > buffer_s:
        raise UserError(f"--mask-hold {hold_s:g} s is longer than --track-buffer {buffer_s:g} s: a lost track is "
                        "forgotten after the buffer, so it cannot stay in the mask longer; raise --track-buffer "
                        "or lower --mask-hold")
    return replace(base, high=high, low=low, buffer_s=buffer_s, hold_s=hold_s)


def check_seconds(value, name):
    """A finite number of seconds >= 0 (0: no hold)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value < 0:
        raise UserError(f"{flag(name)} {value!r}: must be a number of seconds >= 0")
    return float(value)


def dashed_rectangle(img, p1, p2, c, thick):
    """A rectangle outline drawn in dashes of DASH px."""
    (x1, y1), (x2, y2) = p1, p2
    for a, b in (((x1, y1), (x2, y1)), ((x2, y1), (x2, y2)), ((x2, y2), (x1, y2)), ((x1, y2), (x1, y1))):
        n = max(1, int(math.hypot(b[0] - a[0], b[1] - a[1]) // DASH))
        for i in range(0, n, 2):
            s, e = i / n, min(i + 1, n) / n
            cv2.line(img, (round(a[0] + (b[0] - a[0]) * s), round(a[1] + (b[1] - a[1]) * s)),
                     (round(a[0] + (b[0] - a[0]) * e), round(a[1] + (b[1] - a[1]) * e)), c, thick, cv2.LINE_AA)


def draw_tracks(frame, tracks):
    """A copy of ``frame`` with the tracks' mask tinted and each tracked box drawn with ``#id name score``;
    a predicted box (no detection this frame) dashed, labelled with how long it has been predicted."""
    img = shade_mask(frame.copy(), tracks.mask)
    thick = max(1, round(sum(img.shape[:2]) / 600))
    for tb in tracks.tracked:
        x1, y1, x2, y2 = (int(round(v)) for v in tb.box)
        c, name = colour(tb.cls), tracks.names[int(tb.cls)]
        if tb.predicted:
            dashed_rectangle(img, (x1, y1), (x2, y2), c, thick)
            label = f"#{tb.track_id} {name} +{tb.age_s:.2f}s"
        else:
            cv2.rectangle(img, (x1, y1), (x2, y2), c, thick, cv2.LINE_AA)
            label = f"#{tb.track_id} {name} {tb.score:.2f}"
        draw_label(img, (x1, y1), label, c, thick)
    return img


def track_record(result):
    """A frame's JSON record: ``frame``, ``t`` (the tracker's time, s), ``time`` (read, wall clock), the
    image fields and deploy-conf ``detections`` as ``gnv2 predict`` writes them, ``tracks`` and ``mask``
    (the mask's integer pixel rectangles [x1, y1, x2, y2), boxes grown by dilate)."""
    tracks = result.tracks
    record = {"frame": result.index, "t": round(tracks.t, 6), "time": round(result.time, 3)}
    record.update(detections_record(result.name, result.frame.shape, tracks.detections))
    return dict(record, tracks=tracks.to_list(), mask=tracks.rects.tolist())


def track_frames(detector, reader, out, max_frames=None, classes=DYNAMIC_CLASSES, dilate=8):
    """``<stem>.mp4`` and ``<stem>.jsonl`` into ``out`` for each frame of ``reader`` (any source); the records.

    Ctrl-C closes both with every finished frame in them and raises StreamInterrupted with the records.
    """
    stem = safe_name(reader.source.stem)
    video, sink = VideoFile(out / f"{stem}.mp4", reader.out_fps), JsonLines(out / f"{stem}.jsonl")
    results = detector.stream(reader, classes, dilate, max_frames, track=True)
    return write_stream(results, lambda r: (draw_tracks(r.frame, r.tracks), track_record(r)), video, sink,
                        stream_total(reader, max_frames), desc="track")


def track(weights, source, out="runs/track", conf=None, iou=None, max_det=None, threads=None, imgsz=None,
          max_frames=None, reconnect=5, credentials=None, log=None, track_high=None, track_low=None,
          track_buffer=None, mask_hold=None, precision=None, vid_stride=1):
    """What ``gnv2 track`` does: check the settings, the source and ``out``, load ``weights`` once, track,
    save; the records (a robot loops ``Detector.stream(source, track=True)`` instead). The source settings
    are ``predict``'s; ``track_*`` and ``mask_hold`` are ``tracker_config``'s."""
    config = tracker_config(track_high, track_low, track_buffer, mask_hold)
    reader = FrameReader(source, reconnect=reconnect, credentials=credentials, log=log, vid_stride=vid_stride)
    max_frames = None if max_frames is None else check_count(max_frames, "max_frames", 1)
    out = check_out(reader.source, out)
    detector = Detector(weights, conf=conf, iou=iou, max_det=max_det, threads=threads, imgsz=imgsz, tracker=config,
                        precision=precision)
    with reader:
        make_dirs(out)
        return track_frames(detector, reader, out, max_frames)
