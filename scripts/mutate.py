"""Mutation testing of the code the safety claims rest on, with mutmut (``make mutate``).

A *target* is a group of modules and the tests aimed at them (:data:`TARGETS`). For each
target the script lays the packages out at their import paths under
``build/mutate/<target>/``, runs ``mutmut run`` there on one core, and scores it:

    score = (killed + timeout) / (mutants - equivalent)

where a mutant is *killed* when a test fails on it, *timeout* when the tests run past
mutmut's limit (an endless loop is a caught defect), and *equivalent* when it is listed in
``scripts/mutants_equivalent/<target>.toml`` with the reason no test can tell it from the real code.
Survivors (a change no test noticed) are printed by name; ``mutmut show NAME`` in the
target's folder gives the diff. The scores go to ``build/mutate/<target>/score.json`` and
a table on stdout, the one docs/testing.md quotes.

Why the layout: mutmut 3 names a mutant by its file's path (``vlink/detector/x.py`` ->
``vlink.detector.x``) and runs the tests in a copy of the tree. The repository maps the
import names onto folders instead (``vlink.detector`` is ``detector/``, pyproject.toml's
``package-dir``), so a copy of the repository would mutate modules the tests never import.
The working tree is never mutated.

Usage::

    make mutate                                   # every target
    .venv/bin/python scripts/mutate.py tracking resume
    .venv/bin/python scripts/mutate.py --list     # the targets, their files and tests
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUILD = ROOT / "build" / "mutate"
EQUIVALENTS = Path(__file__).resolve().with_name("mutants_equivalent")

#: mutmut's exit codes, as its ``stats.status_by_exit_code`` reads them
#: (a segfault, -11, is the test process crashing on the mutant: a defect caught)
KILLED, SURVIVED, TIMEOUT = {1, 3, -11}, {0}, {36, -24, 24, 152, 255}
NO_TESTS = {5, 33}


@dataclass(frozen=True)
class Target:
    """Modules mutated together and the tests that must notice.

    ``files`` are import paths (``vlink/runtime/tracking.py``); ``tests`` are pytest paths
    or node ids, ``added`` those of them written for the mutation run (``--before`` leaves
    them out: the score the suite had without them). ``deselect`` is a ``-k`` expression
    leaving out tests too slow to run once per mutant (docs/testing.md names each and
    what covers its code). ``aim`` is issue 35's share of non-equivalent mutants to kill.
    """

    files: tuple[str, ...]
    tests: tuple[str, ...]
    aim: float
    added: tuple[str, ...] = ()
    deselect: str = ""

    def selection(self, before: bool) -> tuple[str, ...]:
        """The tests of the run: all of them, or (``before``) those not ``added``."""
        return tuple(t for t in self.tests if not (before and t in self.added))


WA = "tests/test_controller_whole_arm.py::"
TARGETS: dict[str, Target] = {
    "limits": Target(
        files=("vlink/controller/limits.py", "vlink/controller/dls.py"),
        tests=(
            "tests/test_controller_dls.py",
            WA + "test_priority_scale_slows_only_the_operators_part",
            "tests/test_controller_limits_units.py",
        ),
        added=("tests/test_controller_limits_units.py",),
        aim=0.90,
    ),
    "clearance": Target(
        files=("vlink/controller/clearance.py", "vlink/controller/capsules.py"),
        tests=(
            WA + "test_every_capsule_holds_its_mesh_vertex_by_vertex",
            WA + "test_the_column_holds_links_0_and_1_in_any_turn",
            WA + "test_damper_rows_are_the_clearances_derivatives",
            "tests/test_controller_clearance_units.py",
        ),
        added=("tests/test_controller_clearance_units.py",),
        aim=0.90,
    ),
    "filter": Target(
        files=("vlink/controller/beliefs.py", "vlink/controller/whole_arm.py"),
        tests=(
            WA + "test_the_filter_is_the_identity_far_from_balls_and_keeps_every_damper_near_them",
            WA + "test_a_garbled_estimate_keeps_the_last_good_one",
            "tests/test_controller_shared.py::test_stale_estimates_follow_the_policy",
            "tests/test_controller_filter_units.py",
        ),
        added=("tests/test_controller_filter_units.py",),
        aim=0.90,
    ),
    "chain": Target(
        files=(
            "vlink/controller/virtual_chain.py",
            "vlink/controller/shaping.py",
            "vlink/controller/bias_side.py",
        ),
        tests=(
            "tests/test_controller_virtual_chain.py",
            "tests/test_controller_shaping.py",
            "tests/test_controller_shared.py::test_head_on_deadlock_and_its_bias",
            WA + "test_2_the_bias_goes_where_the_arm_has_room",
            "tests/test_controller_chain_units.py",
        ),
        added=("tests/test_controller_chain_units.py",),
        aim=0.90,
    ),
    "shared": Target(
        files=("vlink/controller/shared.py",),
        # the episode tests of tests/test_controller_shared.py (2-8 s each) stay in `make test`
        tests=("tests/test_controller_shared_units.py",),
        added=("tests/test_controller_shared_units.py",),
        aim=0.90,
    ),
    "checker": Target(
        files=("vlink/study/sim.py",),
        tests=(
            "tests/test_controller_collision_checker.py::"
            "test_each_link_placed_into_a_ball_is_a_contact_of_that_link",
            WA + "test_capsule_clearance_never_exceeds_pybullets_distance",
            "tests/test_study_sim_units.py",
        ),
        added=("tests/test_study_sim_units.py",),
        aim=0.90,
    ),
    "tracking": Target(
        files=("vlink/runtime/tracking.py",),
        tests=(
            "tests/test_runtime_tracking.py",
            "tests/test_runtime_association.py",
            "tests/test_runtime_staleness.py",
        ),
        aim=0.90,
        deselect="not over_tcp and not stops_the_arm",
    ),
    "pipeline": Target(
        files=("vlink/runtime/pipeline.py",),
        tests=(
            "tests/test_runtime_api.py",
            "tests/test_runtime_staleness.py",
            "tests/test_perception_first_report.py",
        ),
        aim=0.90,
        deselect="not over_tcp and not stops_the_arm and not serves_one_controller_process"
        " and not missing_model",
    ),
    "resume": Target(
        files=("vlink/training/resume.py", "vlink/training/ema.py"),
        tests=("tests/test_training_resume.py", "tests/test_training_resume_units.py"),
        added=("tests/test_training_resume_units.py",),
        aim=0.90,
        # the end-to-end runs of `vlink train` (20-100 s each; a broken restore can hang
        # their data loader) stay in `make test`; the ModelEMA tests and the unit tests run
        deselect="test_model_ema or resume_units",
    ),
    "sphere_fit": Target(
        files=("vlink/localizer/sphere_fit.py",),
        tests=(
            "tests/test_localizer_kernels.py",
            "tests/test_localizer_analytic.py",
            "tests/test_localizer_api.py",
            "tests/test_localizer_badinput.py",
        ),
        aim=0.80,
        deselect="not naive_methods_are_biased_along_the_ray",
    ),
    "postprocess": Target(
        files=("vlink/detector/postprocess.py",),
        tests=(
            "tests/test_detector_model.py",
            "tests/test_localizer_one_iou.py",
            "tests/test_training_loss.py",
            "tests/test_detector_postprocess_units.py",
        ),
        added=("tests/test_detector_postprocess_units.py",),
        aim=0.80,
    ),
}


class MutateError(RuntimeError):
    """A target or the equivalents file that cannot be used, named in one line."""


def setup_cfg(target: Target, before: bool) -> str:
    """mutmut's ``[mutmut]`` section for ``target`` (a list is one item a line)."""
    cli = ["-p", "no:xdist", "-p", "no:cacheprovider"]
    if target.deselect:
        cli += ["-k", target.deselect]
    lines = [
        "[mutmut]",
        "source_paths =\n    vlink",
        "only_mutate =" + "".join(f"\n    {f}" for f in target.files),
        "pytest_add_cli_args =" + "".join(f"\n    {a}" for a in cli),
        "pytest_add_cli_args_test_selection ="
        + "".join(f"\n    {t}" for t in target.selection(before)),
        "",
    ]
    return "\n".join(lines)


def lay_out(name: str, target: Target, before: bool = False) -> Path:
    """``build/mutate/<name>/`` (``--before``: ``<name>.before/``): each package at its
    import path, the tests, pyproject.toml."""
    stage = BUILD / (f"{name}.before" if before else name)
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    skip = shutil.ignore_patterns("__pycache__", "*.pyc")
    # parents before children: vlink/ first, then vlink/detector/ into it
    for pkg, folder in sorted(setuptools["package-dir"].items(), key=lambda kv: kv[0]):
        shutil.copytree(ROOT / folder, stage / pkg.replace(".", "/"), ignore=skip)
    shutil.copytree(ROOT / "tests", stage / "tests", ignore=skip)
    shutil.copy2(ROOT / "pyproject.toml", stage / "pyproject.toml")
    for f in target.files:
        if not (stage / f).is_file():
            raise MutateError(f"target {name!r}: no module {f} in the laid-out tree")
    (stage / "setup.cfg").write_text(setup_cfg(target, before))
    return stage


def equivalents(name: str) -> dict[str, str]:
    """Mutant name -> why it is equivalent, from ``scripts/mutants_equivalent/<name>.toml``
    (a table of ``"mutant name" = "reason"``)."""
    path = EQUIVALENTS / f"{name}.toml"
    if not path.exists():
        return {}
    try:
        table = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise MutateError(f"{path.name}: not TOML ({e})") from None
    bad = [k for k, v in table.items() if not isinstance(v, str) or not v.strip()]
    if bad:
        raise MutateError(f"{path.name}: {bad[0]!r} needs a reason (a non-empty string)")
    return table


def exit_codes(stage: Path) -> dict[str, int | None]:
    """Every mutant's exit code, read from mutmut's ``mutants/**/*.py.meta`` files."""
    codes: dict[str, int | None] = {}
    for meta in sorted((stage / "mutants").rglob("*.py.meta")):
        codes.update(json.loads(meta.read_text())["exit_code_by_key"])
    return codes


def score(name: str, target: Target, stage: Path, seconds: float) -> dict:
    """The target's counts and score; survivors and the listed equivalents by name."""
    codes = exit_codes(stage)
    equiv = equivalents(name)
    survived = sorted(k for k, c in codes.items() if c in SURVIVED and k not in equiv)
    eq = sorted(k for k, c in codes.items() if c in SURVIVED and k in equiv)
    killed = sum(c in KILLED for c in codes.values())
    timeout = sum(c in TIMEOUT for c in codes.values())
    no_tests = sorted(k for k, c in codes.items() if c in NO_TESTS)
    other = sorted(k for k, c in codes.items() if c not in KILLED | SURVIVED | TIMEOUT | NO_TESTS)
    counted = len(codes) - len(eq)
    result = {
        "target": name,
        "files": list(target.files),
        "mutants": len(codes),
        "killed": killed,
        "timeout": timeout,
        "survived": len(survived),
        "equivalent": len(eq),
        "no_tests": len(no_tests),
        "other": len(other),
        "score": (killed + timeout) / counted if counted else float("nan"),
        "aim": target.aim,
        "seconds": round(seconds, 1),
        "survivors": survived,
        "untested": no_tests,
        "unclassified": other,
    }
    tmp = stage / "score.json.tmp"
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(stage / "score.json")
    return result


def run_target(name: str, target: Target, before: bool = False) -> dict:
    """Lay out, run mutmut on one core, score."""
    stage = lay_out(name, target, before)
    mutmut = Path(sys.executable).with_name("mutmut")
    if not mutmut.exists():
        raise MutateError(f"no mutmut beside {sys.executable}: run `make mutate`")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    t0 = time.monotonic()
    subprocess.run([str(mutmut), "run", "--max-children", "1"], cwd=stage, env=env, check=False)
    return score(name, target, stage, time.monotonic() - t0)


def table(rows: list[dict]) -> str:
    """The scores as docs/testing.md quotes them (markdown)."""
    out = [
        "| target | mutants | killed | timeout | survived | equivalent | no tests | score | aim |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['target']} | {r['mutants']} | {r['killed']} | {r['timeout']} "
            f"| {r['survived']} | {r['equivalent']} | {r['no_tests']} "
            f"| {100 * r['score']:.1f} % | {100 * r['aim']:.0f} % |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("targets", nargs="*", help=f"of {', '.join(TARGETS)} (default: all)")
    parser.add_argument("--list", action="store_true", help="print the targets and stop")
    parser.add_argument(
        "--score-only", action="store_true", help="re-score the last runs (new equivalents)"
    )
    parser.add_argument(
        "--before", action="store_true", help="without the tests written for the mutation run"
    )
    args = parser.parse_args(argv)
    unknown = [t for t in args.targets if t not in TARGETS]
    if unknown:
        print(f"mutate: unknown target {unknown[0]!r} (known: {', '.join(TARGETS)})")
        return 2
    names = args.targets or list(TARGETS)
    if args.list:
        for n in names:
            t = TARGETS[n]
            print(f"{n}: {' '.join(t.files)}\n    tests: {' '.join(t.selection(args.before))}")
        return 0
    rows = []
    try:
        for n in names:
            if args.score_only:
                stage = BUILD / (f"{n}.before" if args.before else n)
                last = stage / "score.json"
                if not last.exists():
                    raise MutateError(f"target {n!r}: no run in {stage} to score")
                seconds = json.loads(last.read_text())["seconds"]
                rows.append(score(n, TARGETS[n], stage, seconds))
            else:
                rows.append(run_target(n, TARGETS[n], args.before))
            r = rows[-1]
            print(f"{n}: {100 * r['score']:.1f} % of {r['mutants'] - r['equivalent']} killed")
            for s in r["survivors"]:
                print(f"    survived: {s}")
    except MutateError as e:
        print(f"mutate: {e}")
        return 2
    print(table(rows))
    return 0 if all(r["score"] >= r["aim"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
