"""The study's statistics (``vlink study analyze``): what the paper's Sec. 5 reports.

The unit of analysis is the participant: a participant's completion time in a condition
is the mean over its recorded trials that reached the goal, its collision count the
number of its recorded trials that touched the obstacle, its workload the NASA-TLX it
filled after the condition. Practice trials are never analysed.

- Collisions per condition and skill group: trials, collided trials, rate, the mean
  count per participant, and the trials that reached the goal (a trial that did not has no
  completion time: it is left out of the time figures, not counted as the time limit).
- Completion time per condition: the mean over participants with a Student-t 95 %
  interval, and the relative change mean_with / mean_without − 1 (the paper: 50.64 s →
  46.27 s, −8.64 %); also the mean of the participants' own changes.
- NASA-TLX per subscale (raw ratings) and overall (weighted, Σ wᵢrᵢ / 15) per condition and
  skill group, with the overall's relative change (the paper: 38.86 → 27.08, −30.33 %).
- Paired tests on the participants with both conditions: paired t (``scipy.stats.ttest_rel``)
  and the Wilcoxon signed-rank test (``scipy.stats.wilcoxon``), two-sided.
- Mixed models condition × skill with a participant random intercept
  (:mod:`vlink.userstudy.mixed`) and their estimated marginal means (Figs. 9b, 10b, 11c).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from vlink.errors import InputError
from vlink.userstudy.store import StudyStore, TrialRecord
from vlink.userstudy.tlx import SUBSCALES, TLXAnswer

SKILLS = ("skilled", "non-skilled")


def relative_change(without: float, with_: float) -> float:
    """with / without − 1: −0.0863 for the paper's 50.64 s → 46.27 s."""
    if not without:
        raise InputError("relative change from a mean of 0 is undefined")
    return with_ / without - 1.0


def mean_ci(values: Sequence[float], level: float = 0.95) -> dict:
    """Mean, Student-t ``level`` interval (None for fewer than 2 values), n."""
    x = np.asarray([v for v in values if v is not None], dtype=np.float64)
    if x.size == 0:
        return {"mean": None, "ci": None, "n": 0}
    m = float(x.mean())
    if x.size < 2:
        return {"mean": m, "ci": None, "n": 1}
    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))
    return {"mean": m, "ci": [m - half, m + half], "n": int(x.size)}


def paired_tests(without: Sequence[float], with_: Sequence[float]) -> dict:
    """Paired t and Wilcoxon signed-rank (two-sided) of ``with_`` against ``without``."""
    a, b = np.asarray(without, np.float64), np.asarray(with_, np.float64)
    out: dict = {"n": int(a.size), "t": None, "t_p": None, "wilcoxon_w": None, "wilcoxon_p": None}
    if a.size < 2 or np.allclose(a, b):
        return out
    t = stats.ttest_rel(a, b)
    out["t"], out["t_p"] = float(t.statistic), float(t.pvalue)
    w = stats.wilcoxon(a, b)
    out["wilcoxon_w"], out["wilcoxon_p"] = float(w.statistic), float(w.pvalue)
    return out


@dataclass
class StudyData:
    """A study's recorded trials and TLX answers, and who is in which group."""

    conditions: tuple[str, ...]
    skill: dict[str, str]
    trials: list[TrialRecord]
    tlx: dict[tuple[str, str], TLXAnswer] = field(default_factory=dict)

    @staticmethod
    def load(store: StudyStore) -> StudyData:
        trials, tlx, skill = [], {}, {}
        for p in store.cfg.participants:
            skill[p.id] = p.skill
            trials += [r for r in store.trials(p.id) if not r.practice]
            for cond, ans in store.tlx(p.id).items():
                tlx[(p.id, cond)] = ans
        return StudyData(store.cfg.conditions, skill, trials, tlx)

    def participant_times(self, cond: str) -> dict[str, float]:
        """Each participant's mean completion time [s] in ``cond`` (goal-reaching trials)."""
        out = {}
        for pid in self.skill:
            t = [
                r.completion_time_s
                for r in self.trials
                if r.participant == pid
                and r.condition == cond
                and r.success
                and r.completion_time_s is not None
            ]
            if t:
                out[pid] = float(np.mean(t))
        return out

    def participant_collisions(self, cond: str) -> dict[str, int]:
        """Each participant's collided recorded trials in ``cond``."""
        out = {}
        for pid in self.skill:
            rs = [r for r in self.trials if r.participant == pid and r.condition == cond]
            if rs:
                out[pid] = sum(r.collisions > 0 for r in rs)
        return out


def _paired(a: dict[str, float], b: dict[str, float]) -> tuple[list[str], list[float], list[float]]:
    ids = [p for p in a if p in b]
    return ids, [a[p] for p in ids], [b[p] for p in ids]


def analyze(data: StudyData) -> dict:
    """Every figure of the module docstring, as a JSON-ready dict."""
    conds = data.conditions
    out: dict = {
        "participants": len(data.skill),
        "conditions": list(conds),
        "groups": {s: sum(v == s for v in data.skill.values()) for s in SKILLS},
    }
    coll = []
    for c in conds:
        for s in (*SKILLS, "all"):
            rs = [
                r
                for r in data.trials
                if r.condition == c and (s == "all" or data.skill[r.participant] == s)
            ]
            per = [
                v
                for p, v in data.participant_collisions(c).items()
                if s == "all" or data.skill[p] == s
            ]
            coll.append(
                {
                    "condition": c,
                    "group": s,
                    "trials": len(rs),
                    "collided": sum(r.collisions > 0 for r in rs),
                    "reached": sum(r.success for r in rs),
                    "rate": (sum(r.collisions > 0 for r in rs) / len(rs)) if rs else None,
                    "per_participant": mean_ci(per),
                }
            )
    out["collisions"] = coll
    times = {c: data.participant_times(c) for c in conds}
    out["time"] = {
        c: {
            "all": mean_ci(list(times[c].values())),
            **{s: mean_ci([v for p, v in times[c].items() if data.skill[p] == s]) for s in SKILLS},
        }
        for c in conds
    }
    tlx_overall = {c: {p: a.overall for (p, cc), a in data.tlx.items() if cc == c} for c in conds}
    out["tlx"] = {
        c: {
            "overall": {
                "all": mean_ci(list(tlx_overall[c].values())),
                **{
                    s: mean_ci([v for p, v in tlx_overall[c].items() if data.skill[p] == s])
                    for s in SKILLS
                },
            },
            "subscales": {
                s: {
                    g: mean_ci(
                        [
                            a.ratings[s]
                            for (p, cc), a in data.tlx.items()
                            if cc == c and (g == "all" or data.skill[p] == g)
                        ]
                    )
                    for g in (*SKILLS, "all")
                }
                for s in SUBSCALES
            },
        }
        for c in conds
    }
    if "with" in conds and "without" in conds:
        out["change"] = {
            "time": _change(times["without"], times["with"]),
            "tlx_overall": _change(tlx_overall["without"], tlx_overall["with"]),
            "collisions": _change(
                {k: float(v) for k, v in data.participant_collisions("without").items()},
                {k: float(v) for k, v in data.participant_collisions("with").items()},
                ratio=False,
            ),
        }
    return out


def _change(without: dict[str, float], with_: dict[str, float], ratio: bool = True) -> dict:
    ids, a, b = _paired(without, with_)
    res: dict = {"participants": ids, "without": a, "with": b, **paired_tests(a, b)}
    if ids:
        ma, mb = float(np.mean(a)), float(np.mean(b))
        res["mean_without"], res["mean_with"] = ma, mb
        if ratio and ma:
            res["relative_change"] = relative_change(ma, mb)
            res["mean_participant_change"] = float(
                np.mean([y / x - 1 for x, y in zip(a, b, strict=True) if x])
            )
    return res
