"""Typed errors. Every error a user can cause derives from :class:`VlinkError`.

The CLI prints a ``VlinkError`` as one line (``vlink: error: ...``) and exits with
status 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn


class VlinkError(Exception):
    """Root of vlink's errors: a user's mistake or a bad input, never a bug."""


class ConfigError(VlinkError, ValueError):
    """A config file or ``key=value`` override is malformed; names the key's path."""


class InputError(VlinkError, ValueError):
    """An argument of the Python API is malformed (an image's dtype or shape, a box, K, a
    transform, an option's value); names what was wrong. A ``ValueError`` too, so callers
    that catch ValueError for a bad argument catch it."""


class DataError(VlinkError):
    """A dataset, image or file on disk is missing, corrupt or inconsistent."""


class ModelError(VlinkError):
    """A model file (checkpoint or ONNX) is missing, corrupt or lacks its metadata."""


class TrainingError(VlinkError):
    """A training run cannot go on (its loss diverged); its last checkpoint is kept."""


def run_script(main: Callable[[], int | None]) -> NoReturn:
    """Run a script's ``main`` (benchmarks/, scripts/) and exit with its status. A
    :class:`VlinkError` (a --data folder that is not a dataset, a missing or corrupt model,
    a bad config) ends it with one line, ``<script>: error: <message>``, and status 2, as
    ``vlink`` does."""
    try:
        code = main()
    except VlinkError as e:
        print(f"{Path(sys.argv[0]).stem}: error: {e}", file=sys.stderr)
        sys.exit(2)
    sys.exit(int(code or 0))
