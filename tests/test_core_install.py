"""scripts/check_disk.py: the install stops up front, with the figures, where it cannot fit."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "check_disk.py"
_spec = importlib.util.spec_from_file_location("check_disk", SCRIPT)
check_disk = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check_disk)
GB = check_disk.GB


@pytest.mark.parametrize(
    ("free_gb", "rc", "said"),
    [(5, 1, "only 5.0 GB is free"), (11, 0, "peaks near 11.5 GB"), (80, 0, "")],
)
def test_a_new_venv_on_the_temporary_folders_disk(free_gb, rc, said):
    code, msg = check_disk.plan(free_gb * GB, free_gb * GB, same_disk=True, installed=0)
    assert code == rc and (said in msg if said else msg == "")
    if rc:
        assert "\n" not in msg and "VLINK_SKIP_DISK_CHECK=1" in msg


def test_a_temporary_folder_on_another_disk_needs_room_for_the_wheels():
    code, msg = check_disk.plan(20 * GB, 2 * GB, same_disk=False, installed=0, tmp="/scratch")
    assert code == 1 and "/scratch" in msg and "TMPDIR" in msg
    assert check_disk.plan(11 * GB, 4 * GB, same_disk=False, installed=0)[0] == 0


def test_a_partial_venv_needs_only_what_it_lacks_and_a_full_one_nothing():
    code, msg = check_disk.plan(5 * GB, 5 * GB, same_disk=True, installed=6 * GB)
    assert code == 0 and "peaks near 5.5 GB" in msg  # 4.7 GB to go, 0.8 GB of wheels
    assert check_disk.plan(3 * GB, 3 * GB, same_disk=True, installed=6 * GB)[0] == 1
    assert check_disk.plan(0, 0, same_disk=True, installed=11 * GB) == (0, "")


def test_the_script_runs_here_and_can_be_skipped(tmp_path):
    def run(**env):
        full = {**os.environ, **env}
        cmd = [sys.executable, str(SCRIPT), str(tmp_path / "new" / ".venv")]
        return subprocess.run(cmd, capture_output=True, text=True, env=full)

    r = run()
    free = check_disk.shutil.disk_usage(tmp_path).free
    assert r.returncode == (0 if free >= check_disk.FINAL else 1), r.stderr
    assert run(VLINK_SKIP_DISK_CHECK="1").returncode == 0
