"""The study's protocol: counterbalanced condition orders and each participant's trials.

Condition order: a balanced Latin square (Williams design). For n conditions the first
row is 0, 1, n−1, 2, n−2, ...; row k adds k (mod n). With n even the n rows balance
first-order carry-over (each condition follows each other once); with n odd the n rows
and their mirror images (2n rows) do. Participant k (in the config's order) takes row
k mod rows, so with two conditions participants alternate without/with and with/without.

Trials: per condition, ``practice_trials`` practice trials (run, not analysed) then
``trials`` recorded ones. Each trial's goal is drawn uniformly from the config's goals
and its scene seed from ``numpy.random.default_rng([seed, participant_index])``, an
explicit generator per participant: the plan does not depend on who else takes part or
in which order sessions are run, and it is saved at setup so that a resumed session runs
the same trials. With ``same_scenes`` every condition's k-th trial has the same goal and
scene (a paired design: a simulated study compares the conditions scene by scene; with
people it invites remembering a scene, which the counterbalanced order only spreads out).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from vlink.errors import InputError
from vlink.userstudy.config import UserStudyConfig


def balanced_latin_square(n: int) -> list[list[int]]:
    """The rows of a balanced Latin square over ``n`` >= 1 conditions (module docstring)."""
    if n < 1:
        raise InputError("need at least one condition")
    first, lo, hi = [0], 1, n - 1
    while len(first) < n:
        first.append(lo)
        lo += 1
        if len(first) < n:
            first.append(hi)
            hi -= 1
    rows = [[(c + k) % n for c in first] for k in range(n)]
    if n % 2:
        rows += [row[::-1] for row in rows]
    return rows


@dataclass(frozen=True)
class TrialSpec:
    """One trial of a participant's plan: which condition, its index within the condition
    (practice trials count from 0 too), the goal's name and the scene's seed."""

    condition: str
    index: int
    practice: bool
    goal: str
    scene_seed: int

    @property
    def key(self) -> str:
        """The trial's file name stem: ``with-03``, ``without-practice-00``."""
        kind = "practice-" if self.practice else ""
        return f"{self.condition}-{kind}{self.index:02d}"

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ParticipantPlan:
    """A participant's session: conditions in their order, then each one's trials."""

    participant: str
    skill: str
    index: int
    order: tuple[str, ...]
    trials: tuple[TrialSpec, ...]

    def to_dict(self) -> dict:
        return {
            "participant": self.participant,
            "skill": self.skill,
            "index": self.index,
            "order": list(self.order),
            "trials": [t.to_dict() for t in self.trials],
        }

    @staticmethod
    def from_dict(d: dict) -> ParticipantPlan:
        return ParticipantPlan(
            str(d["participant"]),
            str(d["skill"]),
            int(d["index"]),
            tuple(d["order"]),
            tuple(
                TrialSpec(
                    str(t["condition"]),
                    int(t["index"]),
                    bool(t["practice"]),
                    str(t["goal"]),
                    int(t["scene_seed"]),
                )
                for t in d["trials"]
            ),
        )


def make_plan(cfg: UserStudyConfig, index: int) -> ParticipantPlan:
    """Participant ``index``'s plan (module docstring)."""
    p = cfg.participants[index]
    rows = balanced_latin_square(len(cfg.conditions))
    order = tuple(cfg.conditions[c] for c in rows[index % len(rows)])
    rng = np.random.default_rng([cfg.seed, index])
    trials = []
    drawn: list[tuple[str, int]] = []
    for cond in order:
        if not cfg.same_scenes:
            drawn = []
        k = 0
        for practice, n in ((True, cfg.practice_trials), (False, cfg.trials)):
            for i in range(n):
                if len(drawn) <= k:
                    drawn.append(
                        (cfg.goals[int(rng.integers(len(cfg.goals)))], int(rng.integers(2**31)))
                    )
                trials.append(TrialSpec(cond, i, practice, *drawn[k]))
                k += 1
    return ParticipantPlan(p.id, p.skill, index, order, tuple(trials))
