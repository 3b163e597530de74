"""Where frames come from: ``--source`` as people type it, for ``gnv2 predict`` and ``Detector.stream``.

An image, a folder of images, a video file, a camera index (``0``), a stream URL (``rtsp://``,
``http(s)://`` ...) or a GStreamer pipeline (text with ``!``). All but the first three are *live*: they
have no end and no frame count, a robot's camera drops when a cable or the Wi-Fi does, and giving up
on the first failed read would end a mission. So a live source that stops delivering is reported in
one line and reopened, a bounded number of times with doubling waits; a source that never opens is
a UserError naming it, so a wrong URL or an absent camera is one line, not a traceback or a hang.
Credentials in a URL (``rtsp://user:pass@cam``) are never printed or used in file names
(``gnv2.utils.redact``); they can also come apart from the URL (``credentials``: an environment
variable or a file, so ``ps`` does not show them) and join it only when the capture opens.
"""

import logging
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

import cv2

from gnv2.datasets.config import IMAGE_SUFFIXES, images_in
from gnv2.datasets.imageio import ImageDecodeError, read_image
from gnv2.runtime.credentials import split_credentials
from gnv2.runtime.videoio import is_utf8, open_video_capture, quiet_log, set_ffmpeg_level, utf8_path
from gnv2.utils.checks import check_count, check_positive
from gnv2.utils.errors import DataError, UnsupportedError, UserError
from gnv2.utils.fileio import safe_name
from gnv2.utils.redact import encode_userinfo, redact, strip_credentials, with_credentials

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v")
STREAM_SCHEMES = ("rtsp", "rtsps", "rtmp", "http", "https", "udp", "tcp")
LIVE_KINDS = ("camera", "url", "gstreamer")
MAX_BACKOFF_S = 8.0
SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://")
LOG = logging.getLogger("gnv2.runtime")


@dataclass(frozen=True)
class Source:
    """What ``--source`` names: ``kind`` (image | folder | video | camera | url | gstreamer), the text
    as given, and the files of an image, folder or video."""

    kind: str
    given: str
    paths: tuple = ()

    @property
    def live(self):
        return self.kind in LIVE_KINDS

    @property
    def shown(self):
        """The source as messages print it: a URL's user:password and query values replaced by ``***``."""
        return redact(self.given, url=self.kind == "url")

    @property
    def stem(self):
        """The stem of the output files: a video's own, ``camera0``, or the URL / pipeline made file-safe."""
        if self.kind in ("image", "video"):
            return safe_name(self.paths[0].stem)
        if self.kind == "folder":
            return safe_name(Path(self.given).name)
        if self.kind == "camera":
            return f"camera{int(self.given)}"
        if self.kind == "gstreamer":
            return "gstreamer"
        text = strip_credentials(self.given)
        return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_.")[:80] or "stream"

    def frame_name(self, index, path=None):
        """The ``image`` field of a frame's record: a folder's file name, else ``<name>#<index>``."""
        if path is not None:
            return safe_name(path.name)
        base = safe_name(self.paths[0].name) if self.kind == "video" else self.stem
        return f"{base}#{index}"


def classify_source(source) -> Source:
    """The Source ``source`` names, or the UserError that it names none.

    A digit string is a camera index (a file named ``0`` is ``./0``); an existing path wins over the
    ``!`` of a pipeline; a URL must use one of STREAM_SCHEMES.
    """
    text = str(source).strip()
    match = SCHEME.match(text)
    if (match or "!" in text) and not os.path.exists(text) and not is_utf8(text):
        raise UserError(f"--source {redact(safe_name(text), url=bool(match))}: not valid UTF-8 text (a URL or "
                        "pipeline must be; write its odd characters %-encoded)")
    if match:
        if match.group(1).lower() not in STREAM_SCHEMES:
            raise UserError(f"--source {redact(text, url=True)}: unsupported URL scheme "
                            f"{match.group(1)!r}; use one of {', '.join(s + '://' for s in STREAM_SCHEMES)}")
        return Source("url", text)
    if text.isdigit():
        return Source("camera", text)
    path = Path(text)
    if not os.path.exists(text) and "!" in text:
        return Source("gstreamer", text)
    return file_source(path)


def file_source(path: Path) -> Source:
    """An image, folder or video Source; os.path's tests, which say False (not OSError) for a name too long."""
    if os.path.isdir(path):
        paths = images_in(path)
        if not paths:
            raise DataError(f"{safe_name(path)}: no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in this folder")
        return Source("folder", str(path), tuple(paths))
    if os.path.exists(path) and not os.path.isfile(path):  # a FIFO or a device would block a reader forever
        raise UserError(f"--source {safe_name(path)}: not a regular file or folder (a pipe, socket or device; "
                        "give a camera by its index: 0)")
    if not os.path.isfile(path):
        raise UserError(f"--source {safe_name(path)}: no such file or folder (nor a camera index, stream URL or "
                        "GStreamer pipeline)")
    if path.suffix.lower() in VIDEO_SUFFIXES:
        return Source("video", str(path), (path,))
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return Source("image", str(path), (path,))
    raise UserError(f"--source {safe_name(path)}: not an image ({', '.join(sorted(IMAGE_SUFFIXES))}) or video "
                    f"({', '.join(VIDEO_SUFFIXES)})")


def has_backend(api) -> bool:
    """Whether this OpenCV build can use videoio backend ``api`` (pip wheels have FFmpeg, no GStreamer)."""
    registry = getattr(cv2, "videoio_registry", None)
    return bool(registry is not None and registry.hasBackend(api))


def capture_args(source: Source, timeout, credentials=None):
    """The cv2.VideoCapture arguments for ``source``: FFmpeg with open/read timeouts for URLs (so a
    silent camera fails a read instead of hanging for OpenCV's 30 s), GStreamer for pipelines; a URL
    gets its ``(user, password)`` here, and only here."""
    if source.kind == "camera":
        return (int(source.given),)
    if source.kind == "gstreamer":
        return (source.given, cv2.CAP_GSTREAMER)
    url = with_credentials(source.given, *credentials) if credentials else encode_userinfo(source.given)
    if has_backend(cv2.CAP_FFMPEG):
        ms = int(max(timeout, 0.001) * 1000)
        return (url, cv2.CAP_FFMPEG, [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms])
    return (url,)


def try_open(source: Source, timeout=10.0, credentials=None, log=None):
    """An opened cv2.VideoCapture of a video or live source, or None; OpenCV's and FFmpeg's own lines
    are held back (``log``: a VideoioLog or a file for them) while it tries: gnv2 says what failed."""
    log = quiet_log(log)
    set_ffmpeg_level(verbose=log.path is not None)
    if source.live:
        cap = open_video_capture(capture_args(source, timeout, credentials), log)
    else:
        with utf8_path(source.given) as name:  # a non-UTF-8 str would crash OpenCV
            cap = open_video_capture((name,), log)
    if cap is None or not cap.isOpened():
        if cap is not None:
            cap.release()
        return None
    if source.kind == "camera":
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # where the driver allows: a slow model sees fresh frames
    return cap


def open_capture(source: Source, timeout=10.0, credentials=None, log=None):
    """An opened capture of ``source``, or the one-line error saying why it is not."""
    cap = try_open(source, timeout, credentials, log)
    if cap is not None:
        return cap
    if source.kind == "video":
        raise DataError(f"{safe_name(source.given)}: not a readable video (empty, truncated, or not a video in "
                        "a format this OpenCV can read)")
    if source.kind == "camera":
        raise UserError(f"--source {source.given}: camera {source.given} could not be opened (not connected, "
                        "not a capture device, or in use by another program)")
    if source.kind == "gstreamer" and not has_backend(cv2.CAP_GSTREAMER):
        raise UnsupportedError(f"--source {source.shown!r}: a GStreamer pipeline ('!'), but this OpenCV build "
                               "has no GStreamer backend (pip's opencv-python-headless has none); use an "
                               "OpenCV built with GStreamer, or give the camera index or stream URL")
    what = "pipeline" if source.kind == "gstreamer" else "stream"
    raise UserError(f"--source {source.shown}: could not open the {what} within {timeout:g} s (unreachable, wrong "
                    "address, path or credentials, or a format this OpenCV cannot read)")


def checked_credentials(source: Source, credentials):
    """``(user, password)`` for a URL source that has none of its own; anything else refused in one line."""
    if source.kind != "url":
        raise UserError(f"--source {source.shown}: credentials apply only to a stream URL (rtsp://, http(s):// ...), "
                        f"not to a {source.kind}")
    if "@" in SCHEME.sub("", source.given):
        raise UserError(f"--source {source.shown}: the URL holds a user:password already; give them once, in "
                        "--credentials-env or --credentials-file only")
    return split_credentials(credentials)


def read_frame(cap):
    """The next BGR frame of ``cap``, or None when it has none (end, drop, timeout, empty frame)."""
    if cap is None:
        return None
    ok, frame = cap.read()
    return frame if ok and frame is not None and frame.size else None


class FrameReader:
    """Iterate ``(index, name, frame, seconds)`` over a source, frames in the order they come.

    ``reconnect`` tries (0: none) with waits of ``backoff`` s doubling to MAX_BACKOFF_S reopen a live
    source that stops delivering; a try that opens but yields no frame counts as failed, so a source
    that accepts connections and sends nothing still ends. ``credentials`` (``"user:password"`` or a
    pair) join a URL only when it opens; ``log`` (a file) collects OpenCV's and FFmpeg's own lines,
    redacted, which are otherwise dropped. ``vid_stride`` keeps every N-th frame (a video's or live
    source's others are grabbed, not decoded; a folder's every N-th image, an image sequence as SLAM data
    sets store them); a kept frame keeps its index in the source, so its time is still index / fps, and
    ``out_fps`` is the rate of the frames kept. ``sleep`` is a parameter for tests.
    """

    def __init__(self, source, reconnect=5, backoff=0.5, timeout=10.0, sleep=time.sleep, credentials=None,
                 log=None, vid_stride=1):
        self.source = source if isinstance(source, Source) else classify_source(source)
        self.vid_stride = check_count(vid_stride, "vid_stride", 1)
        self.reconnect = check_count(reconnect, "reconnect", 0)
        self.backoff, self.timeout = check_positive(backoff, "backoff"), check_positive(timeout, "timeout")
        self.sleep, self.log = sleep, quiet_log(log)
        self.credentials = None if credentials is None else checked_credentials(self.source, credentials)
        self.cap, self.fps, self.total = None, 25.0, None

    def open(self):
        """Open a video or live source now (images are read as they are iterated); returns self."""
        if self.cap is None and self.source.kind not in ("image", "folder"):
            self.cap = open_capture(self.source, self.timeout, self.credentials, self.log)
            self.fps = self.cap.get(cv2.CAP_PROP_FPS) or 25.0
            count = self.cap.get(cv2.CAP_PROP_FRAME_COUNT)
            self.total = int(count) if count and count > 0 else None
        return self

    @property
    def out_fps(self):
        """Frames per second of the frames yielded (a video written from them plays in the source's time)."""
        return self.fps / self.vid_stride

    @property
    def kept_total(self):
        """How many frames a finite source yields (every ``vid_stride``-th of ``total``); None when unknown."""
        return None if self.total is None else -(-self.total // self.vid_stride)

    def close(self):
        if self.cap is not None:
            self.cap.release()
            self.cap = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()

    def frames(self, max_frames=None):
        """The frames, at most ``max_frames`` of them (None: all, or until a live source cannot be reopened)."""
        frames = self.image_frames() if self.source.kind in ("image", "folder") else self.capture_frames()
        max_frames = None if max_frames is None else check_count(max_frames, "max_frames", 1)
        for count, item in enumerate(frames, 1):
            yield item
            if max_frames is not None and count >= max_frames:
                return  # before reading another: a live source would block for it

    def kept_images(self):
        """(index, path) of the images an image or folder source yields: every ``vid_stride``-th, indices kept."""
        return list(enumerate(self.source.paths))[::self.vid_stride]

    def image_frames(self):
        """Each kept image of an image or folder source; a folder's unreadable file is skipped with one warning."""
        for index, path in self.kept_images():
            try:
                frame = read_image(path)
            except ImageDecodeError as e:
                if self.source.kind == "image":
                    raise DataError(f"{safe_name(path)}: {e}") from None
                LOG.warning("skipping %s: %s", safe_name(path), e)
                continue
            yield index, self.source.frame_name(index, path), frame, time.time()

    def capture_frames(self):
        self.open()
        index, failed = 0, 0  # failed: reopening tries since the last frame
        while True:
            with self.log():
                frame = read_frame(self.cap)
            if frame is not None:
                failed = 0
                yield index, self.source.frame_name(index), frame, time.time()
                index += 1 + self.skip()
                continue
            if not self.source.live or (self.total is not None and index >= self.total):
                return  # a file's (or a finite stream's) end, not a drop
            if not self.reopen(index, failed):
                return
            failed += 1

    def skip(self):
        """Grab (without decoding) the ``vid_stride - 1`` frames after a kept one; how many there were."""
        skipped = 0
        with self.log():
            while skipped < self.vid_stride - 1 and self.cap.grab():
                skipped += 1
        return skipped

    def reopen(self, frames_read, failed):
        """One reopening try after a failed read (reported in one line); False when the tries are spent."""
        self.close()
        shown, tries = self.source.shown, f"{self.reconnect} tr{'y' if self.reconnect == 1 else 'ies'}"
        if self.reconnect == 0:
            LOG.warning("%s: no frame after %d frame(s); the stream ends (reopening is off)", shown, frames_read)
            return False
        if failed == 0:
            LOG.warning("%s: no frame after %d frame(s) (connection lost?); reopening, up to %s", shown,
                        frames_read, tries)
        if failed >= self.reconnect:
            LOG.warning("%s: not reopened in %s; the stream ends after %d frame(s)", shown, tries, frames_read)
            return False
        self.sleep(min(self.backoff * 2 ** failed, MAX_BACKOFF_S))
        self.cap = try_open(self.source, self.timeout, self.credentials, self.log)
        if self.cap is not None:
            LOG.warning("%s: reopened (try %d of %d)", shown, failed + 1, self.reconnect)
        return True
