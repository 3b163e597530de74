"""A stream's user and password kept out of the command line, where ``ps`` shows them to every user.

``gnv2 predict --source rtsp://cam/live --credentials-env CAM_CREDS`` (or ``--credentials-file F``,
one line ``user:password``, not readable by every user) gives ``(user, password)``; the FrameReader
puts them into the URL, percent-encoded, only when it opens the capture. No message quotes them.
"""

import os
import stat
from pathlib import Path

from gnv2.runtime.videoio import is_utf8
from gnv2.utils.errors import UserError

MAX_FILE_BYTES = 4096
FORMAT = "expected one line user:password (the password may hold ':')"


def split_credentials(value, where="credentials"):
    """``(user, password)`` from ``"user:password"`` or a pair; ``where`` names it in errors (the value never)."""
    if isinstance(value, (tuple, list)) and len(value) == 2:
        user, password = (str(v) for v in value)
    elif isinstance(value, str):
        user, colon, password = value.rstrip("\r\n").partition(":")
        if not colon:
            raise UserError(f"{where}: no ':' in it; {FORMAT}")
    else:
        raise UserError(f"{where}: {FORMAT}, or a (user, password) pair")
    if not user:
        raise UserError(f"{where}: the user is empty; {FORMAT}")
    if not is_utf8(user + password) or any(c in "\r\n\0" for c in user + password):
        raise UserError(f"{where}: not one line of UTF-8 text; {FORMAT}")
    return user, password


def read_credentials_file(path):
    """The one ``user:password`` line of ``path``: a regular file, at most 4 KiB, not world-readable."""
    where = f"--credentials-file {path}"
    try:
        info = os.stat(path)
    except OSError as e:
        raise UserError(f"{where}: cannot read it ({e.strerror})") from None
    if not stat.S_ISREG(info.st_mode):
        raise UserError(f"{where}: not a regular file; {FORMAT}")
    if info.st_mode & stat.S_IROTH:
        raise UserError(f"{where}: readable by every user (mode {stat.filemode(info.st_mode)}); "
                        f"`chmod 600 {path}` and run again")
    if info.st_size > MAX_FILE_BYTES:
        raise UserError(f"{where}: {info.st_size} bytes; {FORMAT}")
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as e:
        raise UserError(f"{where}: cannot read it ({e.strerror})") from None
    except UnicodeDecodeError:
        raise UserError(f"{where}: not UTF-8 text; {FORMAT}") from None
    lines = [line for line in text.splitlines() if line.strip()]
    if len(lines) != 1:
        raise UserError(f"{where}: {len(lines)} non-empty lines; {FORMAT}")
    return split_credentials(lines[0], where)


def credentials_from(env=None, file=None, environ=None):
    """``(user, password)`` from environment variable ``env`` or file ``file`` (one of them), or None."""
    if env and file:
        raise UserError("--credentials-env and --credentials-file: give one of them")
    if file:
        return read_credentials_file(file)
    if not env:
        return None
    value = (os.environ if environ is None else environ).get(env)
    if not value:
        raise UserError(f"--credentials-env {env}: that environment variable is not set or empty; "
                        f"`export {env}=user:password` first (or use --credentials-file)")
    return split_credentials(value, f"--credentials-env {env}")
