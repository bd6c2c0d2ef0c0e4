"""scripts/check_disk.sh: the install stops up front, with the figures, where it cannot fit."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "check_disk.sh"


def _run(tmp_path: Path, free_mb: int, venv: Path | None = None, **env: str):
    """Run the check with a ``df`` on the PATH that reports ``free_mb`` available."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    fake = bin_dir / "df"
    fake.write_text(
        "#!/bin/sh\n"
        "echo 'Filesystem 1048576-blocks Used Available Capacity Mounted on'\n"
        f"echo '/dev/fake 300000 1000 {free_mb} 1% /fake'\n"
    )
    fake.chmod(0o755)
    venv = venv or tmp_path / "new" / ".venv"
    full_env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", **env}
    return subprocess.run(
        ["bash", str(SCRIPT), str(venv)], capture_output=True, text=True, env=full_env
    )


@pytest.mark.parametrize(
    ("free_mb", "rc", "said"),
    [
        (5 * 1024, 1, "only 5.0 GB is free on /fake"),
        (12 * 1024, 0, "may run out"),
        (80 * 1024, 0, ""),
    ],
)
def test_check_disk_stops_warns_or_passes_by_the_free_space(tmp_path, free_mb, rc, said):
    r = _run(tmp_path, free_mb)
    assert r.returncode == rc, r.stderr
    assert (said in r.stderr) if said else r.stderr == ""
    if rc:
        assert len(r.stderr.strip().splitlines()) == 1 and "VLINK_SKIP_DISK_CHECK=1" in r.stderr


def test_check_disk_skips_an_existing_venv_and_on_request(tmp_path):
    venv = tmp_path / ".venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / "python").write_text("#!/bin/sh\n")
    (venv / "bin" / "python").chmod(0o755)
    assert _run(tmp_path, 100, venv).returncode == 0
    assert _run(tmp_path, 100, VLINK_SKIP_DISK_CHECK="1").returncode == 0
