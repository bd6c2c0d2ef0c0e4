"""The files vlink ships (the default detector, the job configs), found from any folder.

They are package data: ``models/`` installs as ``vlink.models`` and ``configs/`` as
``vlink.configs`` (pyproject.toml), so :mod:`importlib.resources` finds them the same way in
a checkout's editable install and in a wheel installed into another environment. Every job
resolves a shipped file through :func:`shipped` or :func:`given_or_shipped`.

>>> shipped("models/yolov2_balls.onnx").name
'yolov2_balls.onnx'
"""

from __future__ import annotations

import os
import sys
from importlib.resources import files
from pathlib import Path, PurePosixPath

from vlink.errors import InputError

#: the first part of a shipped file's repository-relative path -> the package holding it
PACKAGES = {"models": "vlink.models", "configs": "vlink.configs"}

#: the shipped detector, as jobs and docs name it
DEFAULT_MODEL = "models/yolov2_balls.onnx"


def shipped(rel: str | os.PathLike[str]) -> Path:
    """The installed copy of the shipped file (or folder) at repository-relative ``rel``
    (``models/yolov2_balls.onnx``, ``configs/sim/teleop.yaml``). It need not exist: the
    caller checks, as for any path. InputError where ``rel`` is outside ``models/`` and
    ``configs/``."""
    parts = PurePosixPath(os.fspath(rel).replace(os.sep, "/")).parts
    if not parts or parts[0] not in PACKAGES or ".." in parts:
        raise InputError(
            f"{os.fspath(rel)!r} is not a shipped file: those are under models/ or configs/"
        )
    return Path(os.fspath(files(PACKAGES[parts[0]]).joinpath(*parts[1:])))


def is_shipped_name(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is relative, under ``models/`` or ``configs/`` and names a shipped
    file."""
    p = Path(path)
    if p.is_absolute() or ".." in p.parts or p.parts[:1] not in {(k,) for k in PACKAGES}:
        return False
    return shipped(p).is_file()


def given_or_shipped(
    path: str | os.PathLike[str], what: str = "file", *, quiet: bool = False
) -> Path:
    """``path`` as given where it is there (or absolute, or names no shipped file); a
    relative ``models/...`` or ``configs/...`` one that is not here but names a shipped file
    is that file, and the job says so in one line on stderr (``what`` names it there;
    ``quiet``: no line, for a path resolved again on every episode)."""
    p = Path(path)
    if p.exists() or not is_shipped_name(p):
        return p
    found = shipped(p)
    if not quiet:
        print(
            f"vlink: {what} {str(p)!r} is not here: using the shipped {found}",
            file=sys.stderr,
        )
    return found
