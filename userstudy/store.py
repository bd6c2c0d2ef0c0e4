"""The study folder: everything of a study, saved per participant, written atomically.

    STUDY/
      study.yaml                          the resolved UserStudyConfig
      participants/<id>/session.json      the participant's plan (protocol.ParticipantPlan)
      participants/<id>/trials/<key>.json one finished trial (TrialRecord), key e.g. with-02
      participants/<id>/tlx/<cond>.json   the NASA-TLX filled after condition <cond>
      analysis/                           what ``vlink study analyze`` writes

Every file goes through :mod:`vlink.io` (a temporary file, fsync, rename), so a session
killed mid-trial leaves every finished trial whole and the running one absent: resuming
runs that trial again and nothing else. The folders are made private to their owner
(mode 0700): participant data stays on this machine, and nothing of vlink sends it
anywhere (the TLX form listens on the loopback interface only).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from vlink.config import read_yaml, validate_config
from vlink.errors import ConfigError, DataError
from vlink.io import write_json
from vlink.userstudy.config import UserStudyConfig
from vlink.userstudy.protocol import ParticipantPlan, TrialSpec, make_plan
from vlink.userstudy.tlx import TLXAnswer, TLXError


@dataclass(frozen=True)
class TrialRecord:
    """One finished trial (JSON-ready through :meth:`to_dict`). Times [s], lengths [m];
    ``completion_time_s`` is None where the goal was not reached in the time limit;
    ``collisions`` counts the trial's contacts (0 or 1: a trial is scored as collided or
    not, as Fig. 9b counts them)."""

    participant: str
    skill: str
    condition: str
    index: int
    practice: bool
    goal: str
    scene_seed: int
    operator: str
    success: bool
    collisions: int
    completion_time_s: float | None
    min_clearance_m: float
    path_length_m: float
    active_time_s: float = 0.0
    peak_force_n: float = 0.0

    @property
    def key(self) -> str:
        return TrialSpec(self.condition, self.index, self.practice, self.goal, 0).key

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> TrialRecord:
        names = {f.name for f in fields(TrialRecord)}
        return TrialRecord(**{k: v for k, v in d.items() if k in names})


def private_dir(path: Path) -> Path:
    """Make ``path`` (and parents) with mode 0700 where new; DataError where it cannot."""
    try:
        missing = [d for d in (path, *path.parents) if not d.exists()]
        for d in reversed(missing):
            d.mkdir(mode=0o700, exist_ok=True)
    except OSError as e:
        raise DataError(f"cannot create study folder {str(path)!r}: {e.strerror}") from None
    return path


def read_json(path: Path, what: str, fix: str) -> dict:
    """The JSON object in ``path``; DataError in one line naming ``what`` and the file,
    with ``fix`` (what to do), where it is missing, unreadable or not a JSON object."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"{what} {str(path)!r} not found; {fix}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        msg = getattr(e, "msg", "not UTF-8 text")
        raise DataError(f"{what} {str(path)!r} is corrupt ({msg}); {fix}") from None
    if not isinstance(data, dict):
        raise DataError(f"{what} {str(path)!r} is corrupt (not a JSON object); {fix}")
    return data


class StudyStore:
    """A study folder (module docstring): set up by :meth:`setup`, opened by :meth:`open`."""

    def __init__(self, folder: str | os.PathLike[str], cfg: UserStudyConfig) -> None:
        self.folder, self.cfg = Path(folder), cfg

    # -- the study ------------------------------------------------------------------------
    @staticmethod
    def setup(cfg: UserStudyConfig, folder: str | os.PathLike[str]) -> StudyStore:
        """Write ``study.yaml`` and every participant's plan. A folder set up before takes
        the same config again (nothing changes) or one that adds participants after the
        ones it had; any other change is refused (its sessions were run under the old one)."""
        folder = private_dir(Path(folder))
        path = folder / "study.yaml"
        if path.exists():
            old = StudyStore.open(folder).cfg
            n = len(old.participants)
            same_rest = old.model_dump(exclude={"participants"}) == cfg.model_dump(
                exclude={"participants"}
            )
            if not same_rest or cfg.participants[:n] != old.participants:
                raise ConfigError(
                    f"study folder {str(folder)!r} was set up with another config; only "
                    "participants may be added after the ones it has: give another folder"
                )
        cfg.save(path)
        store = StudyStore(folder, cfg)
        for i, p in enumerate(cfg.participants):
            d = private_dir(store.participant_dir(p.id))
            if not (d / "session.json").exists():
                write_json(d / "session.json", make_plan(cfg, i).to_dict())
        return store

    @staticmethod
    def open(folder: str | os.PathLike[str]) -> StudyStore:
        """The study set up in ``folder``; DataError naming it where there is none."""
        folder = Path(folder)
        path = folder / "study.yaml"
        if not path.is_file():
            raise DataError(
                f"{str(folder)!r} is not a study folder (no study.yaml): run "
                "vlink study setup first"
            )
        try:
            data = read_yaml(path)
        except ConfigError as e:
            raise DataError(f"study file {str(path)!r} is corrupt: {e}") from None
        return StudyStore(folder, validate_config(UserStudyConfig, data, source=str(path)))

    def participant_dir(self, pid: str) -> Path:
        return self.folder / "participants" / pid

    def _known(self, pid: str) -> None:
        try:
            self.cfg.participant(pid)
        except KeyError:
            ids = ", ".join(p.id for p in self.cfg.participants)
            raise ConfigError(f"unknown participant {pid!r}; this study has: {ids}") from None

    # -- a participant's files ------------------------------------------------------------
    def plan(self, pid: str) -> ParticipantPlan:
        """The participant's saved plan; DataError naming the session file where corrupt."""
        self._known(pid)
        path = self.participant_dir(pid) / "session.json"
        fix = "run vlink study setup again with the study's config to rewrite it"
        data = read_json(path, "session file", fix)
        try:
            plan = ParticipantPlan.from_dict(data)
        except (KeyError, TypeError, ValueError) as e:
            raise DataError(
                f"session file {str(path)!r} is corrupt (bad entry {e}); {fix}"
            ) from None
        if plan.participant != pid:
            raise DataError(
                f"session file {str(path)!r} is corrupt (it is "
                f"{plan.participant!r}'s, not {pid!r}'s); {fix}"
            )
        return plan

    def trial_path(self, pid: str, key: str) -> Path:
        return self.participant_dir(pid) / "trials" / f"{key}.json"

    def save_trial(self, rec: TrialRecord) -> None:
        d = private_dir(self.participant_dir(rec.participant) / "trials")
        write_json(d / f"{rec.key}.json", rec.to_dict())

    def trials(self, pid: str) -> list[TrialRecord]:
        """The participant's finished trials, in the plan's order."""
        out = []
        for spec in self.plan(pid).trials:
            path = self.trial_path(pid, spec.key)
            if not path.exists():
                continue
            data = read_json(path, "trial file", "delete it to run that trial again")
            try:
                out.append(TrialRecord.from_dict(data))
            except TypeError as e:
                raise DataError(
                    f"trial file {str(path)!r} is corrupt ({e}); delete it to run that trial again"
                ) from None
        return out

    def tlx_path(self, pid: str, condition: str) -> Path:
        return self.participant_dir(pid) / "tlx" / f"{condition}.json"

    def save_tlx(self, pid: str, condition: str, answer: TLXAnswer) -> None:
        d = private_dir(self.participant_dir(pid) / "tlx")
        write_json(d / f"{condition}.json", answer.to_dict())

    def tlx(self, pid: str) -> dict[str, TLXAnswer]:
        """The participant's NASA-TLX answers by condition (those filled so far)."""
        out = {}
        for cond in self.cfg.conditions:
            path = self.tlx_path(pid, cond)
            if path.exists():
                fix = "delete it to present that NASA-TLX again"
                try:
                    out[cond] = TLXAnswer.from_dict(read_json(path, "NASA-TLX file", fix))
                except TLXError as e:
                    raise DataError(
                        f"NASA-TLX file {str(path)!r} is corrupt ({e}); {fix}"
                    ) from None
        return out
