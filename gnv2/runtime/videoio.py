"""OpenCV's VideoCapture, kept quiet and kept from crashing: what ``sources`` opens frames with.

FFmpeg and OpenCV print their own lines to stderr (``[tcp @ 0x..] Connection refused``, URLs with
their passwords among them), so a failed open would be two lines and maybe a leak. FFmpeg reads its
level from ``OPENCV_FFMPEG_LOGLEVEL`` once, at its first use in the process, so it is set (quiet,
unless the user set it) before the first capture opens, and OpenCV's own level is silenced while one
opens or reads; file descriptor 2, where FFmpeg writes directly, is caught in a temp file around each
open (VideoioLog). With a log file (``gnv2 predict --verbose``) their lines are wanted instead: fd 2
is caught around each read too, and what landed there is appended to the log, redacted. OpenCV also
crashes (SIGSEGV) on a ``str`` path that is not valid UTF-8, so such a video is opened through a
symlink with a plain name.
"""

import logging
import os
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

import cv2

from gnv2.utils.errors import WriteError
from gnv2.utils.redact import redact

FFMPEG_QUIET = "-8"  # AV_LOG_QUIET
LOG = logging.getLogger("gnv2.runtime")


def set_ffmpeg_level(verbose=False):
    """FFmpeg quiet for this process, unless the user chose a level (FFmpeg reads it at its first use).

    Verbose leaves it unset: FFmpeg then prints its errors itself, to file descriptor 2, where
    VideoioLog catches them (a level set through OpenCV prints with ``printf``, to stdout).
    """
    if not verbose:
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", FFMPEG_QUIET)


def is_utf8(text):
    try:
        str(text).encode("utf-8")
        return True
    except UnicodeEncodeError:
        return False


@contextmanager
def utf8_path(path):
    """A name of ``path`` OpenCV can take: itself, or a symlink with a plain name while it opens."""
    if is_utf8(path):
        yield str(path)
        return
    with tempfile.TemporaryDirectory(prefix="gnv2-source-") as folder:
        link = os.path.join(folder, "source" + Path(path).suffix.lower())
        os.symlink(os.path.abspath(os.fsencode(path)), link)
        yield link  # FFmpeg holds the file open from here on, so the link can go when this ends


@contextmanager
def opencv_level(level):
    api = getattr(getattr(cv2, "utils", None), "logging", None)
    if api is None:
        yield
        return
    before = api.getLogLevel()
    api.setLogLevel(getattr(api, level))
    try:
        yield
    finally:
        api.setLogLevel(before)


class VideoioLog:
    """Where OpenCV's and FFmpeg's own lines go while a capture opens or reads: nowhere, or (``path``)
    appended to that file, redacted.

    An open is always caught at file descriptor 2, so FFmpeg stays off stderr even in a process where
    something else set it up loud first (and OpenCV's own readers print there too: "Unexpected element"
    for a truncated AVI); without a log, what was caught goes to the ``gnv2.runtime`` logger at DEBUG,
    redacted. A read is caught only for the log: without one the quiet level is enough, and a robot's
    other threads keep their stderr while a read waits for a frame.
    """

    def __init__(self, path=None):
        self.path = None if path is None else Path(path)

    def __call__(self, opening=False):
        """A context for one open (``opening``) or read."""
        if self.path is None and not opening:
            return opencv_level("LOG_LEVEL_SILENT")
        return self.captured()

    @contextmanager
    def captured(self):
        try:
            held = tempfile.TemporaryFile()
        except OSError:  # no room for a temp file: the quiet levels alone
            with opencv_level("LOG_LEVEL_SILENT"):
                yield
            return
        sys.stderr.flush()
        saved = os.dup(2)
        level = "LOG_LEVEL_SILENT" if self.path is None else "LOG_LEVEL_WARNING"
        with held, opencv_level(level):
            os.dup2(held.fileno(), 2)
            try:
                yield
            finally:
                sys.stderr.flush()
                os.dup2(saved, 2)
                os.close(saved)
                held.seek(0)
                self.hand_on(held.read().decode("utf-8", "backslashreplace").splitlines())

    def hand_on(self, lines):
        """Every caught line, redacted, to the log file, or to the logger at DEBUG."""
        if self.path is None:
            for line in lines:
                LOG.debug("videoio: %s", redact(line))
        elif lines:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                with open(self.path, "a", encoding="utf-8") as log:
                    log.writelines(redact(line) + "\n" for line in lines)
            except OSError as e:
                raise WriteError(self.path, e) from None


def quiet_log(log):
    """A VideoioLog from what callers pass: None, a path, or a VideoioLog."""
    return log if isinstance(log, VideoioLog) else VideoioLog(log)


def open_video_capture(args, log):
    """cv2.VideoCapture(*args) with its lines held back (``log``, a VideoioLog); None when OpenCV raises."""
    with log(opening=True):
        try:
            return cv2.VideoCapture(*args)
        except cv2.error:
            return None


def quiet_process(verbose=False):
    """For a command that owns its process (``gnv2 predict``): FFmpeg quiet (unless ``verbose``) and
    OpenCV's own level at errors, so its warnings do not make a one-line error two lines."""
    set_ffmpeg_level(verbose)
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")  # read when cv2 loads, if it has not yet
    api = getattr(getattr(cv2, "utils", None), "logging", None)
    if api is not None:
        api.setLogLevel(api.LOG_LEVEL_ERROR)
