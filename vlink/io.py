"""Atomic, never-half-written file output.

Every file vlink writes goes through :func:`atomic_write` (or a helper built on it):
the bytes land in a temporary file in the same folder, are flushed and fsync'd, then
renamed over the target with :func:`os.replace`, which is atomic on POSIX. A killed
process leaves at worst a stray ``.tmp-*`` file, never a truncated target, so a
resumed job may trust every file whose final name exists.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

from vlink.errors import DataError

TMP_PREFIX = ".tmp-"


def _file_mode() -> int:
    """The mode ``open()`` would give a new file (0o666 less the umask); mkstemp gives 0o600."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


_FILE_MODE = _file_mode()


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], *, durable: bool = True) -> Iterator[BinaryIO]:
    """Open a binary file that appears at ``path`` only once fully written.

    ``durable=False`` skips the fsync: the rename alone already guarantees that a killed
    process never leaves a truncated target; the fsync adds safety against power loss,
    at a cost per file that matters for jobs writing thousands of small files.

    >>> with atomic_write("/tmp/vlink-doctest.bin") as f:
    ...     _ = f.write(b"abc")
    """
    path = check_file_target(path)
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX + path.name + ".", dir=path.parent)
    try:
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def not_a_file(path: str | os.PathLike[str]) -> str:
    """Why ``path``, which a job was to read, is not a file: ``"is a folder, not a file"``
    or ``"not found"`` (for messages like ``f"model file {path!r} {why}"``)."""
    return "is a folder, not a file" if Path(path).is_dir() else "not found"


def check_file_target(path: str | os.PathLike[str], *, make_folder: bool = True) -> Path:
    """``path`` as a file to write: DataError naming it where a folder stands there or its
    folder cannot be made or written (call it before a long job, so that the job's result is
    not lost at the end). ``make_folder=False`` only checks that the folder could be made."""
    path = Path(path)
    if path.is_dir():
        raise DataError(f"output file {str(path)!r} is a folder: give a file name")
    (ensure_writable_dir if make_folder else check_can_create)(path.parent)
    return path


def split_holding(path: str | os.PathLike[str]) -> Path | None:
    """The dataset split that ``path`` is or lies in (resolved): a folder holding
    ``annotations.json`` and ``rgb/``, as ``vlink synth`` writes them; None where none."""
    here = Path(path).resolve()
    for folder in (here, *here.parents):
        if (folder / "annotations.json").is_file() and (folder / "rgb").is_dir():
            return folder
    return None


def check_output_file(path: str | os.PathLike[str]) -> Path:
    """:func:`check_file_target` for a job's one output file, and DataError where ``path`` is
    a file of a dataset split's own (its annotations.json, or one in its rgb/, depth/ or
    labels/): a report or a sheet there would replace the data (of another split than the one
    the job reads, too). A file of one's own beside them (a sheet, a report) may be written
    and written again. Nothing is created: a refused job leaves no empty folder behind."""
    path = check_file_target(path, make_folder=False)
    split = split_holding(path.parent)
    # the folder resolved, not the file: a link there to a file elsewhere is still the split's
    where = path.parent.resolve() / path.name
    own = split is not None and (
        where == split / "annotations.json"
        or where.relative_to(split).parts[0] in ("rgb", "depth", "labels")
    )
    if own and path.exists():
        raise DataError(
            f"output {str(path)!r} is a file of the dataset split {str(split)!r}, and would "
            "overwrite it: give another path"
        )
    return path


def check_not_over_inputs(
    out: str | os.PathLike[str],
    inputs: Iterable[tuple[str, str | os.PathLike[str] | None]],
    *,
    folder: bool = False,
) -> None:
    """DataError where writing ``out`` would replace one of a job's ``inputs`` (``("model",
    path)``, ``("dataset split", folder)``; None skipped): where it is an input, or, as a file,
    an existing file inside an input folder (a report over the split's annotations, a sheet
    over a frame), or, as a ``folder`` of outputs, one inside an input folder. Paths are
    compared resolved, so a split reached through a link is still itself; a new file beside
    an input's files is allowed."""
    o = Path(out).resolve()
    for what, path in inputs:
        if path is None:
            continue
        q = Path(path).resolve()
        inside = q.is_dir() and o.is_relative_to(q)
        if o == q or (inside and (folder or o.exists())):
            where = "is" if o == q else "lies inside"
            did = "write into it" if folder else "overwrite it"
            raise DataError(
                f"output {str(out)!r} {where} the {what} {str(path)!r}, and would {did}: "
                "give another path"
            )


def write_bytes(path: str | os.PathLike[str], data: bytes, *, durable: bool = True) -> None:
    """Atomically write ``data`` to ``path`` (see :func:`atomic_write` for ``durable``)."""
    with atomic_write(path, durable=durable) as f:
        f.write(data)


def write_text(path: str | os.PathLike[str], text: str, *, durable: bool = True) -> None:
    """Atomically write UTF-8 ``text`` to ``path``."""
    write_bytes(path, text.encode("utf-8"), durable=durable)


def create_text(path: str | os.PathLike[str], text: str) -> bool:
    """Write UTF-8 ``text`` to ``path`` whole, only where no file is there: True where this
    call made it, False where one was there already (another process may have made it a
    moment before; read it). A temporary file is hard-linked into place, which fails where
    the name exists, so two processes can never both think they made it."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX + path.name + ".", dir=path.parent)
    try:
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            f.write(text.encode("utf-8"))
            f.flush()
            os.fsync(f.fileno())
        try:
            os.link(tmp, path)
        except FileExistsError:
            return False
        except OSError:  # a file system without hard links: an exclusive create instead
            try:
                with open(path, "xb") as f:
                    f.write(text.encode("utf-8"))
            except FileExistsError:
                return False
        return True
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def write_json(
    path: str | os.PathLike[str], obj: Any, *, indent: int | None = 2, durable: bool = True
) -> None:
    """Atomically write ``obj`` as strict JSON (keys in insertion order, UTF-8); a NaN or
    infinite float (an undefined figure, e.g. the precision of no detections) is ``null``, as
    JSON has no NaN."""
    try:
        text = json.dumps(obj, indent=indent, ensure_ascii=False, allow_nan=False)
    except ValueError:
        text = json.dumps(_finite_or_none(obj), indent=indent, ensure_ascii=False, allow_nan=False)
    write_text(path, text + "\n", durable=durable)


def _finite_or_none(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None (dicts, lists, tuples walked)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite_or_none(v) for v in obj]
    return obj


def ensure_writable_dir(path: str | os.PathLike[str]) -> Path:
    """Create ``path`` (and parents) if needed and check that files can be written in it.

    Raises :class:`DataError` naming the folder when it cannot be created or written.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DataError(f"cannot create output folder {str(path)!r}: {e.strerror}") from None
    if not path.is_dir():
        raise DataError(f"output path {str(path)!r} exists and is not a folder")
    if not os.access(path, os.W_OK | os.X_OK):
        raise DataError(f"output folder {str(path)!r} is not writable")
    return path


def check_can_create(path: str | os.PathLike[str]) -> Path:
    """``path`` as a folder a job will make later: DataError naming it where its nearest
    existing ancestor is a file or cannot be written; nothing is created now."""
    path = Path(path)
    up = path.absolute()
    while not up.exists() and up != up.parent:
        up = up.parent
    if not up.is_dir():
        raise DataError(f"cannot create output folder {str(path)!r}: {str(up)!r} is a file")
    if not os.access(up, os.W_OK | os.X_OK):
        raise DataError(f"cannot create output folder {str(path)!r}: {str(up)!r} is not writable")
    return path


def hold_folder(folder: str | os.PathLike[str], job: str) -> BinaryIO:
    """Take ``folder``'s lock for the life of the returned file (close it, or let the
    process end, to let go): a second ``job`` into the same folder is refused in one line
    instead of interleaving its files with the first's. An advisory ``flock`` on
    ``folder/.vlink.lock``, released by the kernel however the holder ends."""
    import fcntl

    path = Path(folder) / ".vlink.lock"
    f = path.open("ab")
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        raise DataError(
            f"{str(folder)!r} is in use by another {job} (it holds {path.name}): "
            "wait for it to end, or give another --out"
        ) from None
    return f


def remove_stale_tmp(folder: str | os.PathLike[str], min_age_s: float = 0.0) -> int:
    """Delete ``.tmp-*`` leftovers of a killed run in ``folder`` that were last written at
    least ``min_age_s`` seconds ago (so that a live writer's file, which another process
    sharing the folder would otherwise take for one, is left alone); return how many."""
    n = 0
    folder = Path(folder)
    if folder.is_dir():
        now = time.time()
        for p in folder.glob(TMP_PREFIX + "*"):
            with contextlib.suppress(FileNotFoundError):
                if now - p.stat().st_mtime >= min_age_s:
                    p.unlink()
                    n += 1
    return n
