"""Typed configs of the study with people (``vlink study``): participants, protocol, the
simulated participants' operator and TLX answer models.

Validated once at load (:func:`vlink.config.load_config`), frozen afterwards. Every key is
documented in ``configs/study/userstudy.yaml``.
"""

from __future__ import annotations

import re
from typing import Literal

from pydantic import Field, field_validator, model_validator

from vlink.config import Config
from vlink.errors import ConfigError

#: the conditions a study may hold: the shared controller's avoidance off or on
KNOWN_CONDITIONS = ("without", "with")

Skill = Literal["skilled", "non-skilled"]

_ID = re.compile(r"^[A-Za-z0-9_-]{1,32}$")


class Participant(Config):
    """One participant: a pseudonymous id (letters, digits, ``_``, ``-``; never a name) and
    the skill group (``skilled``: practised at teleoperation, ``non-skilled``: not)."""

    id: str
    skill: Skill

    @field_validator("id")
    @classmethod
    def _pseudonym(cls, v: str) -> str:
        if not _ID.match(v):
            raise ConfigError(
                f"participant id {v!r} must be 1-32 letters, digits, '_' or '-' (a pseudonym "
                "such as P01, which also names the participant's folder)"
            )
        return v


class HumanModelConfig(Config):
    """The human-operator model (:mod:`vlink.userstudy.human`), per skill group where the
    groups differ. Times [s], lengths [m], speeds [m/s]."""

    #: each sub-movement is planned from the tool seen this long ago [s]
    reaction_delay_s: float = Field(0.25, ge=0, le=2)
    #: Fitts's law T = a + b log2(A / W + 1): a [s]
    fitts_a_s: float = Field(0.4, ge=0, le=10)
    #: b [s/bit] per skill group
    fitts_b_s: dict[str, float] = Field(
        default_factory=lambda: {"skilled": 1.0, "non-skilled": 1.4}
    )
    #: W, the goal's tolerance [m]
    target_width_m: float = Field(0.02, gt=0, le=0.5)
    #: a sub-movement covers this fraction of the way to its via-point
    submove_fraction: float = Field(0.6, gt=0, le=1)
    #: checking the screens between sub-movements [s], per skill group
    dwell_s: dict[str, float] = Field(default_factory=lambda: {"skilled": 1.5, "non-skilled": 2.2})
    #: multiplies a, b and the dwell (calibrated on the paper's 50.64 s)
    time_scale: float = Field(1.2088, gt=0, le=20)
    #: the belief's depth error of the ball [m], per group (calibrated)
    depth_sigma_m: dict[str, float] = Field(
        default_factory=lambda: {"skilled": 0.08, "non-skilled": 0.1875}
    )
    #: the belief's error in every direction [m]
    lateral_sigma_m: float = Field(0.008, ge=0, le=0.5)
    #: clearance kept round the believed ball, beyond its and the tool's radii [m]
    margin_m: float = Field(0.04, ge=0, le=0.5)
    #: the ball enters the hand-eye cameras within this distance [m]
    view_range_m: float = Field(0.25, gt=0, le=2)
    #: sub-movements starting this near the believed surface are slower [m]
    caution_m: float = Field(0.12, ge=0, le=1)
    #: ... by this factor (the steering law)
    caution_slowdown: float = Field(2.0, ge=1, le=20)
    #: motor noise: direction [rad] and relative amplitude of a sub-movement
    heading_noise: float = Field(0.05, ge=0, le=1)
    #: peak speed of a sub-movement [m/s]
    max_speed: float = Field(0.12, gt=0, le=1)
    #: with the algorithm: head straight for the goal (false: detour as without)
    trust_avoidance: bool = True

    @field_validator("fitts_b_s", "dwell_s", "depth_sigma_m")
    @classmethod
    def _per_group(cls, v: dict[str, float]) -> dict[str, float]:
        if set(v) != {"skilled", "non-skilled"}:
            raise ConfigError(f"needs exactly the groups skilled and non-skilled, got {sorted(v)}")
        if any(x < 0 for x in v.values()):
            raise ConfigError("values must be >= 0")
        return v


class AnswerModelConfig(Config):
    """How a simulated participant fills the NASA-TLX (:mod:`vlink.userstudy.answers`)."""

    #: each subscale's rating before the terms below
    base: dict[str, float] = Field(
        default_factory=lambda: {
            "mental": 35.0,
            "physical": 20.0,
            "temporal": 25.0,
            "performance": 20.0,
            "effort": 30.0,
            "frustration": 20.0,
        }
    )
    #: rating points at a collision rate of 1 (every trial collided)
    per_collision: dict[str, float] = Field(
        default_factory=lambda: {
            "mental": 10.0,
            "physical": 2.0,
            "temporal": 5.0,
            "performance": 25.0,
            "effort": 8.0,
            "frustration": 30.0,
        }
    )
    #: rating points per unit of ln(mean time / reference_time_s)
    per_log_time: dict[str, float] = Field(
        default_factory=lambda: {
            "mental": 10.0,
            "physical": 8.0,
            "temporal": 15.0,
            "performance": 5.0,
            "effort": 15.0,
            "frustration": 8.0,
        }
    )
    #: the time at which per_log_time adds nothing [s]
    reference_time_s: float = Field(40.0, gt=0)
    #: a trial that came this near the ball without touching it [m]
    near_miss_m: float = Field(0.05, gt=0, le=1)
    #: rating points at a near-miss rate of 1
    per_near_miss: dict[str, float] = Field(
        default_factory=lambda: {
            "mental": 8.0,
            "physical": 0.0,
            "temporal": 2.0,
            "performance": 4.0,
            "effort": 4.0,
            "frustration": 8.0,
        }
    )
    #: added to every rating of a non-skilled participant
    non_skilled_offset: float = Field(8.0, ge=-50, le=50)
    #: a participant's response bias, drawn once (sd, rating points)
    participant_sigma: float = Field(6.0, ge=0, le=50)
    #: each rating's own noise (sd, rating points)
    answer_sigma: float = Field(4.0, ge=0, le=50)
    #: the pairwise picks' Bradley-Terry temperature
    choice_temperature: float = Field(0.5, gt=0, le=10)

    @field_validator("base", "per_collision", "per_log_time", "per_near_miss")
    @classmethod
    def _six(cls, v: dict[str, float]) -> dict[str, float]:
        from vlink.userstudy.tlx import SUBSCALES

        if set(v) != set(SUBSCALES):
            raise ConfigError(f"needs exactly the subscales {list(SUBSCALES)}, got {sorted(v)}")
        return v


class UserStudyConfig(Config):
    """``vlink study``: one study with people (or simulated participants).

    ``conditions`` are run in a counterbalanced order (balanced Latin square over the
    participants); each condition has ``practice_trials`` unrecorded trials, then
    ``trials`` recorded ones, each with a goal drawn from ``goals`` by the participant's
    seeded generator; the NASA-TLX follows each condition.
    """

    #: pseudonymous ids and skill groups (never names)
    participants: tuple[Participant, ...] = Field(min_length=1)
    #: without: eq. 1 alone; with: the obstacle avoidance (eq. 5)
    conditions: tuple[str, ...] = KNOWN_CONDITIONS
    #: recorded trials per condition
    trials: int = Field(3, ge=1, le=100)
    #: unrecorded trials before each condition's recorded ones
    practice_trials: int = Field(1, ge=0, le=20)
    #: goal balls, drawn per trial
    goals: tuple[str, ...] = ("red_ball", "yellow_ball", "white_ball")
    #: seed of every participant's plan and of the simulated participants
    seed: int = Field(0, ge=0)
    #: every condition's k-th trial on the same goal and scene (paired)
    same_scenes: bool = False
    #: a trial not at its goal by then ends without a time [s]
    time_limit_s: float = Field(150.0, gt=0, le=1800)
    #: the simulated trials' control rate [Hz]
    control_rate_hz: float = Field(100.0, ge=100, le=5000)
    #: the simulated trials' teleop config (YAML path; null: the defaults)
    teleop: str | None = None
    #: the human-operator model of simulated participants
    human: HumanModelConfig = HumanModelConfig()
    #: how simulated participants fill the NASA-TLX
    answers: AnswerModelConfig = AnswerModelConfig()

    @field_validator("conditions")
    @classmethod
    def _conditions(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        for c in v:
            if c not in KNOWN_CONDITIONS:
                raise ConfigError(f"unknown condition {c!r}; known: {', '.join(KNOWN_CONDITIONS)}")
        if len(set(v)) != len(v) or not v:
            raise ConfigError("conditions must be given once each, at least one")
        return v

    @field_validator("goals")
    @classmethod
    def _goals(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        if not v or len(set(v)) != len(v):
            raise ConfigError("goals must be given once each, at least one")
        return v

    @model_validator(mode="after")
    def _unique_ids(self) -> UserStudyConfig:
        seen: dict[str, str] = {}
        for p in self.participants:
            first = seen.get(p.id.lower())  # folders on a case-insensitive disk would merge
            seen.setdefault(p.id.lower(), p.id)
            if first is not None:
                same = "" if first == p.id else f" (as {first!r} too: ids differ by more than case)"
                raise ConfigError(f"participant id {p.id!r} is given twice{same}")
        return self

    def participant(self, pid: str) -> tuple[int, Participant]:
        """The index and entry of participant ``pid``; KeyError where there is none."""
        for i, p in enumerate(self.participants):
            if p.id == pid:
                return i, p
        raise KeyError(pid)
