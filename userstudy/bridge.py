"""A person's trials through ``vlink teleop``: the condition's scenes out, its trials in.

A session with a person runs in the live teleoperation page (``vlink teleop``, docs/
teleop.md), one condition at a time:

    vlink study scenes STUDY --participant P01 --condition without --out s.yaml
    vlink teleop --scenes s.yaml --no-avoidance --out STUDY/participants/P01/teleop/without
    vlink study import STUDY --participant P01 --condition without
    vlink study tlx STUDY --participant P01 --condition without

:func:`condition_scenes` writes the condition's planned trials (practice first, then the
recorded ones) as a scenes file, each scene named by its trial key (``without-02``), with
the scene each trial has in a simulated session (:func:`vlink.userstudy.trials.trial_scene`).
:func:`import_session` reads the session folder's ``summary.json`` (one episode per finished
trial, each with its scene's name) and saves every planned trial found there as a
:class:`~vlink.userstudy.store.TrialRecord` of operator ``person``; a trial already in the
study is kept (a second import adds only what is new), an episode whose name is no trial of
the condition is refused.
"""

from __future__ import annotations

import os
from pathlib import Path

from vlink.errors import ConfigError, DataError
from vlink.io import write_text
from vlink.userstudy.store import StudyStore, TrialRecord, read_json


def _condition_trials(store: StudyStore, pid: str, condition: str):
    plan = store.plan(pid)
    if condition not in plan.order:
        raise ConfigError(f"unknown condition {condition!r}; this study has: "
                          f"{', '.join(plan.order)}")  # fmt: skip
    return plan, [t for t in plan.trials if t.condition == condition]


def condition_scenes(store: StudyStore, pid: str, condition: str, teleop) -> dict:
    """The scenes file (as a mapping) of ``pid``'s trials in ``condition``; ``teleop`` the
    study's :class:`~vlink.study.config.TeleopConfig`."""
    from vlink.userstudy.trials import trial_scene

    _, trials = _condition_trials(store, pid, condition)
    scenes = []
    for spec in trials:
        sc = trial_scene(teleop, spec)
        scenes.append({
            "name": spec.key,
            "start": sc.start.tolist(),
            "goal": sc.goal.tolist(),
            "obstacles": [{"center": b.center_world.tolist(), "radius": float(b.radius),
                           "velocity": b.velocity.tolist()} for b in sc.obstacles],
        })  # fmt: skip
    return {"scenes": scenes}


def write_condition_scenes(store: StudyStore, pid: str, condition: str, teleop,
                           out: str | os.PathLike[str]) -> Path:  # fmt: skip
    import yaml

    data = condition_scenes(store, pid, condition, teleop)
    head = (f"# vlink study scenes: participant {pid}, condition {condition}: run them with\n"
            f"# vlink teleop --scenes {Path(out).name}"
            f"{' --no-avoidance' if condition == 'without' else ''} --out "
            f"{store.participant_dir(pid) / 'teleop' / condition}\n")  # fmt: skip
    write_text(out, head + yaml.safe_dump(data, sort_keys=False))
    return Path(out)


def import_session(store: StudyStore, pid: str, condition: str,
                   session: str | os.PathLike[str] | None = None) -> list[TrialRecord]:  # fmt: skip
    """Save the trials of ``vlink teleop``'s folder ``session`` (default
    ``STUDY/participants/<pid>/teleop/<condition>``) into the study; the records added."""
    plan, trials = _condition_trials(store, pid, condition)
    folder = Path(session) if session is not None else (
        store.participant_dir(pid) / "teleop" / condition)  # fmt: skip
    path = folder / "summary.json"
    data = read_json(path, "teleop summary", "give the folder vlink teleop wrote (--out)")
    episodes = data.get("episodes")
    if not isinstance(episodes, list):
        raise DataError(f"teleop summary {str(path)!r} is corrupt (no 'episodes' list)")
    by_key = {t.key: t for t in trials}
    added = []
    for k, ep in enumerate(episodes):
        name = ep.get("scene_name") if isinstance(ep, dict) else None
        if name not in by_key:
            raise DataError(f"teleop summary {str(path)!r}: episode {k} is scene {name!r}, "
                            f"not a trial of {pid}'s {condition!r} condition")  # fmt: skip
        if ep.get("avoidance") is not None and bool(ep["avoidance"]) != (condition == "with"):
            raise DataError(f"teleop summary {str(path)!r}: episode {k} ran with the avoidance "
                            f"{'on' if ep['avoidance'] else 'off'}, but {condition!r} has it "
                            f"{'on' if condition == 'with' else 'off'}")  # fmt: skip
        spec = by_key[name]
        if store.trial_path(pid, spec.key).exists():
            continue
        rec = TrialRecord(
            participant=pid, skill=plan.skill, condition=condition, index=spec.index,
            practice=spec.practice, goal=spec.goal, scene_seed=spec.scene_seed,
            operator="person", success=bool(ep.get("success")),
            collisions=int(bool(ep.get("collided"))),
            completion_time_s=ep.get("completion_time_s"),
            min_clearance_m=float(ep.get("min_link_obstacle_m", float("nan"))),
            path_length_m=float(ep.get("path_length_m", 0.0)),
            active_time_s=float(ep.get("active_time_s", 0.0)),
            peak_force_n=float(ep.get("peak_force_n", 0.0)),
        )  # fmt: skip
        store.save_trial(rec)
        added.append(rec)
    return added
