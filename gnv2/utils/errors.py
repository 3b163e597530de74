"""Errors that describe a mistake in the user's input.

The CLI prints these as one line (no stack trace) and exits with ``exit_code``; the Python API lets them
propagate so that callers can catch them.
"""


class UserError(Exception):
    """A problem the user can fix: bad argument, malformed file, missing data."""

    exit_code = 2


class ConfigError(UserError):
    """A model, data, train or grid YAML that cannot be used; the message names file, row and problem."""


class DataError(UserError):
    """A dataset that cannot be read."""


class CheckpointError(UserError):
    """A weights file that is missing, corrupt, or would need unsafe unpickling."""


class UnsupportedError(UserError):
    """A feature that needs something this machine does not have (e.g. TensorRT without a GPU)."""

    exit_code = 3


class WriteError(UserError, OSError):
    """A file or folder gnv2 could not write (read-only folder, full disk, file-size limit).

    Raised by the write helpers (``gnv2.utils.fileio``) with the path and the system's reason, so every
    command says ``cannot write PATH: REASON`` in one line. It is also an OSError, so code that already
    tolerates a failed write (a read-only dataset's label cache) keeps doing so.
    """

    def __init__(self, path, reason, message=None):
        errno, reason = getattr(reason, "errno", None), getattr(reason, "strerror", None) or str(reason)
        super().__init__(errno, reason)
        self.path, self.reason = str(path), reason
        self.message = message or f"cannot write {path}: {reason}"

    def __str__(self):
        return self.message
