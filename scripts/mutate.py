"""Mutation testing of ``detector/postprocess.py`` with mutmut (``make mutate``).

mutmut 3 names a mutant by its file's path (``vlink/detector/postprocess.py`` ->
``vlink.detector.postprocess``) and runs the tests in a copy of the tree, ``mutants/``. The
repository maps the import names onto folders instead (``vlink.detector`` is
``detector/``, pyproject.toml's ``package-dir``), so the copy would mutate a module the
tests never import. This script lays the packages out as their import names under
``build/mutate/`` (``vlink/detector/``, ``vlink/runtime/``, ...), with the tests and
pyproject.toml beside them, runs ``mutmut run`` there on one core and prints
``mutmut results`` (the surviving mutants: each a change no test noticed).

Usage::

    make mutate                           # detector/postprocess.py, its tests
    .venv/bin/python scripts/mutate.py    # the same, mutmut installed
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STAGE = ROOT / "build" / "mutate"
#: the module mutated, by its import path
TARGET = "vlink/detector/postprocess.py"
#: the tests that exercise it (mutmut runs, per mutant, only those that reach its function)
TESTS = [
    "tests/test_detector_model.py",
    "tests/test_localizer_one_iou.py",
    "tests/test_training_loss.py",
]
#: mutmut's config: a list is one item a line
SETUP_CFG = "\n".join(
    [
        "[mutmut]",
        "source_paths =\n    vlink",
        f"only_mutate =\n    {TARGET}",
        "pytest_add_cli_args =\n    -p\n    no:xdist\n    -p\n    no:cacheprovider",
        "pytest_add_cli_args_test_selection =" + "".join(f"\n    {t}" for t in TESTS),
        "",
    ]
)


def lay_out() -> None:
    """``build/mutate/``: each package at its import path, the tests, pyproject.toml."""
    shutil.rmtree(STAGE, ignore_errors=True)
    STAGE.mkdir(parents=True)
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    skip = shutil.ignore_patterns("__pycache__", "*.pyc")
    # parents before children: vlink/ first, then vlink/detector/ into it
    for name, folder in sorted(setuptools["package-dir"].items(), key=lambda kv: kv[0]):
        shutil.copytree(ROOT / folder, STAGE / name.replace(".", "/"), ignore=skip)
    shutil.copytree(ROOT / "tests", STAGE / "tests", ignore=skip)
    shutil.copy2(ROOT / "pyproject.toml", STAGE / "pyproject.toml")
    (STAGE / "setup.cfg").write_text(SETUP_CFG)


def main() -> int:
    lay_out()
    mutmut = Path(sys.executable).with_name("mutmut")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    run = subprocess.run([str(mutmut), "run", "--max-children", "1"], cwd=STAGE, env=env)
    subprocess.run([str(mutmut), "results"], cwd=STAGE, env=env)
    print(f"mutants and their diffs: cd {STAGE} && {mutmut} show NAME")
    return run.returncode


if __name__ == "__main__":
    sys.exit(main())
