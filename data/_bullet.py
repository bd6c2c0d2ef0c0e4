"""``import pybullet`` without its C-level banner on stdout (it would land in job output).

Every vlink module imports pybullet as ``from vlink.data._bullet import p``.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Send C-level stdout to /dev/null for the block (flushing C's buffer before restoring)."""
    try:
        sys.stdout.flush()
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        with contextlib.suppress(Exception):
            ctypes.CDLL(None).fflush(None)
        os.dup2(saved, fd)
        os.close(saved)


with quiet_stdout():
    import pybullet as p  # noqa: E402

__all__ = ["p", "quiet_stdout"]
