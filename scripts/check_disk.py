"""Room for the install, checked before pip starts rather than found out minutes in.

Measured on a fresh Python 3.11 venv on x86_64, sampling the free space twice a second:
.venv holds 10.7 GB when done (PyPI's torch is a CUDA build: 7.1 GB with its nvidia-* and
triton wheels), and the Makefile's staged install peaks at 11.5 GB, because pip keeps each
step's downloaded wheels (3.8 GB for the torch step) in the temporary folder until that step
ends. Where the venv's disk cannot hold what is still missing, or the temporary folder (when on
another disk) cannot hold the torch step's wheels, this stops with the figures; where the
margin is under 1 GB it says so and goes on. A pip cache, where pip keeps one, needs room
of its own, not counted here.

Usage: python scripts/check_disk.py VENV_DIR    (VLINK_SKIP_DISK_CHECK=1 skips it)
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

GB = 1024**3
FINAL = 10.7 * GB  #: .venv when done
PEAK = 11.5 * GB  #: the staged install's peak, wheels in a temporary folder on the same disk
WHEELS = 3.8 * GB  #: the torch step's downloaded wheels
MARGIN = 1.0 * GB  #: under this much to spare, a note


def existing_dir(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (symlinks resolved)."""
    path = path.resolve()
    while not path.is_dir():
        path = path.parent
    return path


def used_bytes(path: Path) -> int:
    """Disk space taken by the files under ``path`` (0 if it does not exist)."""
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            try:
                total += os.lstat(os.path.join(root, f)).st_blocks * 512
            except OSError:
                pass
    return total


def plan(
    free_venv: int, free_tmp: int, same_disk: bool, installed: int, tmp: str = "/tmp"
) -> tuple[int, str]:
    """(exit code, message) from the free bytes on the venv's disk and on the temporary
    folder's (``tmp``), whether they are one disk, and the bytes of the venv already there."""
    grow = max(0.0, FINAL - installed)  # what .venv has still to take
    peak = grow + (PEAK - FINAL if same_disk and grow else 0)  # with the last step's wheels

    def gb(b: float) -> str:
        return f"{b / GB:.1f} GB"

    if free_venv < grow:
        return 1, (
            f"vlink: the install needs {gb(grow)} more disk for .venv (10.7 GB when done, "
            f"11.5 GB at the peak) and only {gb(free_venv)} is free there: free some space "
            "(or set VLINK_SKIP_DISK_CHECK=1 to try anyway)"
        )
    if not same_disk and grow and free_tmp < WHEELS:
        return 1, (
            f"vlink: pip holds about {gb(WHEELS)} of downloaded wheels in {tmp} and only "
            f"{gb(free_tmp)} is free there: free some space or point TMPDIR at a larger disk "
            "(or set VLINK_SKIP_DISK_CHECK=1 to try anyway)"
        )
    if grow and free_venv < peak + MARGIN:
        return 0, f"vlink: note: {gb(free_venv)} free, the install peaks near {gb(peak)}"
    return 0, ""


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: check_disk.py VENV_DIR", file=sys.stderr)
        return 2
    if os.environ.get("VLINK_SKIP_DISK_CHECK") == "1":
        return 0
    venv = Path(argv[0])
    where, tmp = existing_dir(venv), existing_dir(Path(tempfile.gettempdir()))
    same = os.stat(where).st_dev == os.stat(tmp).st_dev
    installed = used_bytes(venv.resolve()) if venv.exists() else 0
    free_venv, free_tmp = shutil.disk_usage(where).free, shutil.disk_usage(tmp).free
    rc, msg = plan(free_venv, free_tmp, same, installed, str(tmp))
    if msg:
        print(msg, file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
