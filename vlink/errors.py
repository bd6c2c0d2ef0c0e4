"""Typed errors. Every error a user can cause derives from :class:`VlinkError`.

The CLI prints a ``VlinkError`` as one line (``vlink: error: ...``) and exits with
status 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class VlinkError(Exception):
    """Root of vlink's errors: a user's mistake or a bad input, never a bug."""


class ConfigError(VlinkError, ValueError):
    """A config file or ``key=value`` override is malformed; names the key's path."""


class DataError(VlinkError):
    """A dataset, image or file on disk is missing, corrupt or inconsistent."""


class ModelError(VlinkError):
    """A model file (checkpoint or ONNX) is missing, corrupt or lacks its metadata."""


class TrainingError(VlinkError):
    """A training run cannot go on (its loss diverged); its last checkpoint is kept."""
