"""The answer model: how a simulated participant fills the NASA-TLX after a condition.

Ratings. From the condition's recorded trials: the collision rate c (collided trials /
trials), the near-miss rate m (trials that came within ``near_miss_m`` of the obstacle
without touching it), and the mean completion time T (trials that reached the goal; the
time limit for one that did not). Subscale s is rated

    r_s = base_s + per_collision_s c + per_near_miss_s m + per_log_time_s ln(T / T_ref)
          + [non-skilled] non_skilled_offset + b_p + e_s

with b_p ~ N(0, participant_sigma²) the participant's response bias (drawn once per
participant) and e_s ~ N(0, answer_sigma²) per answer, rounded to the nearest 5 and
clipped to 0-100. The terms follow what the paper's participants reported: collisions
and the knowledge that none could happen weigh most on frustration and performance
(Sec. 5.3), a longer task on temporal demand and effort.

Weights. Each of the 15 pairs, in the order the form shows them, is decided by a
Bradley-Terry choice: subscale a is picked over b with probability
σ((u_a − u_b) / τ), u_s = r_s / 100 + z_s, z_s ~ N(0, 0.3²) the participant's own sense
of what matters (drawn once per participant), τ = ``choice_temperature``.

Everything is drawn from generators passed in: the participant's trait generator (the
same seed each time, so one person keeps one bias) and the answer's own.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vlink.errors import InputError
from vlink.userstudy.config import AnswerModelConfig
from vlink.userstudy.store import TrialRecord
from vlink.userstudy.tlx import SUBSCALES, TLXAnswer, pair_key, pair_order


def trial_figures(
    records: Sequence[TrialRecord], time_limit_s: float, near_miss_m: float
) -> tuple[float, float, float]:
    """(collision rate, near-miss rate, mean time [s]) of a condition's recorded trials."""
    if not records:
        raise InputError("a NASA-TLX answer needs the condition's trials")
    n = len(records)
    c = sum(r.collisions > 0 for r in records) / n
    m = sum(r.collisions == 0 and r.min_clearance_m < near_miss_m for r in records) / n
    t = float(
        np.mean(
            [
                r.completion_time_s
                if r.success and r.completion_time_s is not None
                else time_limit_s
                for r in records
            ]
        )
    )
    return c, m, t


def simulated_tlx(
    cfg: AnswerModelConfig,
    skill: str,
    records: Sequence[TrialRecord],
    time_limit_s: float,
    trait_rng: np.random.Generator,
    rng: np.random.Generator,
) -> TLXAnswer:
    """A filled NASA-TLX for one condition (module docstring)."""
    bias = trait_rng.normal(0.0, cfg.participant_sigma)
    z = trait_rng.normal(0.0, 0.3, len(SUBSCALES))
    c, m, t = trial_figures(records, time_limit_s, cfg.near_miss_m)
    lt = float(np.log(t / cfg.reference_time_s))
    off = cfg.non_skilled_offset if skill == "non-skilled" else 0.0
    ratings = {}
    for s in SUBSCALES:
        r = (
            cfg.base[s]
            + cfg.per_collision[s] * c
            + cfg.per_near_miss[s] * m
            + cfg.per_log_time[s] * lt
            + off
            + bias
            + rng.normal(0.0, cfg.answer_sigma)
        )
        ratings[s] = int(np.clip(5 * round(r / 5), 0, 100))
    u = {s: ratings[s] / 100 + z[i] for i, s in enumerate(SUBSCALES)}
    order = pair_order(rng)
    choices = {}
    for a, b in order:
        p_a = 1.0 / (1.0 + np.exp(-(u[a] - u[b]) / cfg.choice_temperature))
        choices[pair_key(a, b)] = a if rng.random() < p_a else b
    return TLXAnswer(ratings, choices, tuple(order))
