"""Simulated participants through the whole kit: sessions with model operators, the TLX
filled by the answer model, and the study's analysis written to its folder.

A simulated participant is a study participant like any other (same plan, same session
runner, same files); only ``run_trial`` and ``ask_tlx`` are models: the trial runs the
operator ``operator`` (:data:`vlink.userstudy.trials.OPERATORS`) in simulation, and the
TLX comes from :func:`vlink.userstudy.answers.simulated_tlx` with the participant's trait
generator ``default_rng([seed, index, 1000])`` and the answer's own
``default_rng([seed, index, 1001 + condition's place in the study's conditions])``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vlink.config import load_config
from vlink.io import write_json, write_text
from vlink.userstudy.analysis import StudyData, analyze
from vlink.userstudy.answers import simulated_tlx
from vlink.userstudy.config import UserStudyConfig
from vlink.userstudy.store import StudyStore, TrialRecord


def teleop_config(cfg: UserStudyConfig):
    """The teleop config of the study's simulated trials: ``cfg.teleop`` (a YAML path) or
    the defaults, with the study's time limit and control rate. The rate is 100 Hz by
    default, not ``vlink run``'s 500: a person's trial lasts about a minute, and at these
    speeds (at most 0.12 m/s) the two rates give the same trials (docs/userstudy.md)."""
    from vlink.study.config import TeleopConfig

    return load_config(
        TeleopConfig,
        cfg.teleop,
        [f"episode.time_limit_s={cfg.time_limit_s}", f"arm.control_rate_hz={cfg.control_rate_hz}"],
        overrides_are="the study's time_limit_s and control_rate_hz",
    )


def model_tlx(cfg: UserStudyConfig, index: int, skill: str):
    """``ask_tlx(condition, records)`` of simulated participant ``index``."""

    def ask(condition: str, records: list[TrialRecord]):
        k = cfg.conditions.index(condition)
        return simulated_tlx(
            cfg.answers,
            skill,
            records,
            cfg.time_limit_s,
            np.random.default_rng([cfg.seed, index, 1000]),
            np.random.default_rng([cfg.seed, index, 1001 + k]),
        )

    return ask


def simulate_sessions(
    store: StudyStore,
    operator: str = "human",
    participants: list[str] | None = None,
    on_trial: Callable[[TrialRecord], None] | None = None,
) -> dict[str, dict[str, int]]:
    """Run (or resume) the sessions of ``participants`` (all by default) with simulated
    operators; what each call ran, by participant."""
    from vlink.userstudy.session import run_session
    from vlink.userstudy.trials import SimTrialRunner

    cfg = store.cfg
    runner = SimTrialRunner(teleop_config(cfg), cfg.human)
    ran = {}
    try:
        for pid in participants or [p.id for p in cfg.participants]:
            index, p = cfg.participant(pid)
            ran[pid] = run_session(
                store,
                pid,
                lambda spec, p=p: runner(spec, p.id, p.skill, operator)[0],
                model_tlx(cfg, index, p.skill),
                on_trial,
            )
    finally:
        runner.close()
    return ran


def analyze_folder(
    folder: str | os.PathLike[str], out: str | os.PathLike[str] | None = None, plots: bool = True
) -> dict:
    """Analyse the study in ``folder`` into ``out`` (default ``folder/analysis``):
    ``analysis.json`` (every figure and model), ``report.md`` and the figures. Returns
    ``{"result", "models", "report", "files"}``."""
    from vlink.userstudy.figures import plot_all
    from vlink.userstudy.mixed import study_models
    from vlink.userstudy.report import report_markdown

    store = StudyStore.open(folder)
    data = StudyData.load(store)
    result = analyze(data)
    models = study_models(data)
    out = Path(out) if out is not None else store.folder / "analysis"
    out.mkdir(parents=True, exist_ok=True, mode=0o700)
    report = report_markdown(result, models, f"vlink study: {store.folder.name}")
    files: dict[str, Path] = {"analysis": out / "analysis.json", "report": out / "report.md"}
    write_json(files["analysis"], {"result": result, "models": models})
    write_text(files["report"], report)
    if plots:
        files.update(plot_all(result, models, out))
    return {"result": result, "models": models, "report": report, "files": files}
