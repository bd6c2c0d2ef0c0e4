"""NASA-TLX (Hart & Staveland, 1988): six subscale ratings and the 15 pairwise comparisons.

Ratings: each subscale 0-100 in steps of 5 (100 the most demanding; ``performance`` runs
from "perfect", 0, to "failure", 100, as on the paper form). Weights: each of the
C(6, 2) = 15 pairs is shown once and the participant picks the subscale that contributed
more to the workload; subscale i's weight w_i is how often it was picked (0-5), and
Σ w_i = 15. The overall (weighted) workload is

    OW = Σ_i w_i r_i / 15

(the paper's Fig. 11b: 38.86 without the algorithm, 27.08 with it).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from vlink.errors import VlinkError

#: the six subscales, in the order of the form
SUBSCALES = ("mental", "physical", "temporal", "performance", "effort", "frustration")

#: what each subscale asks (the form's labels)
QUESTIONS = {
    "mental": "Mental demand: how mentally demanding was the task?",
    "physical": "Physical demand: how physically demanding was the task?",
    "temporal": "Temporal demand: how hurried or rushed was the pace of the task?",
    "performance": "Performance: how successful were you in doing what you were asked "
    "(0 perfect, 100 failure)?",
    "effort": "Effort: how hard did you have to work to reach your level of performance?",
    "frustration": "Frustration: how insecure, discouraged, irritated, stressed and annoyed "
    "were you?",
}

#: the 15 pairs (i < j in SUBSCALES order)
PAIRS: tuple[tuple[str, str], ...] = tuple(itertools.combinations(SUBSCALES, 2))


class TLXError(VlinkError, ValueError):
    """A NASA-TLX answer is malformed; names the subscale or pair and the value."""


def pair_key(a: str, b: str) -> str:
    """The key of the pair {a, b}, independent of the order shown: ``"effort|mental"``."""
    return "|".join(sorted((a, b)))


def pair_order(rng: np.random.Generator) -> list[tuple[str, str]]:
    """The 15 pairs in a random order, each with a random left/right side (the form shows
    ``(left, right)``), drawn from ``rng``."""
    order = rng.permutation(len(PAIRS))
    flip = rng.random(len(PAIRS)) < 0.5
    return [(PAIRS[k][1], PAIRS[k][0]) if f else PAIRS[k] for k, f in zip(order, flip, strict=True)]


def check_rating(name: str, value: object) -> int:
    """``value`` as a rating of subscale ``name``: an integer 0-100 in steps of 5."""
    if name not in SUBSCALES:
        raise TLXError(f"unknown NASA-TLX subscale {name!r}; subscales: {', '.join(SUBSCALES)}")
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise TLXError(f"NASA-TLX rating {name}={value!r} is not a number")
    if not (0 <= value <= 100) or value % 5 != 0:
        raise TLXError(f"NASA-TLX rating {name}={value!r} is out of range: 0-100 in steps of 5")
    return int(value)


@dataclass(frozen=True)
class TLXAnswer:
    """One filled NASA-TLX: ``ratings`` {subscale: 0-100, step 5} and ``choices``
    {pair_key: the subscale picked}, every subscale and every pair exactly once.
    ``order`` is the pairs as they were shown (for the record)."""

    ratings: dict[str, int]
    choices: dict[str, str]
    order: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        missing = [s for s in SUBSCALES if s not in self.ratings]
        if missing:
            raise TLXError(f"NASA-TLX ratings missing for {', '.join(missing)}")
        for name, v in self.ratings.items():
            check_rating(name, v)
        want = {pair_key(a, b): (a, b) for a, b in PAIRS}
        unknown = sorted(set(self.choices) - set(want))
        if unknown:
            raise TLXError(f"NASA-TLX comparison {unknown[0]!r} is not one of the 15 pairs")
        missing = sorted(set(want) - set(self.choices))
        if missing:
            raise TLXError(
                f"NASA-TLX comparisons missing: {len(missing)} of 15 ({missing[0]}, ...)"
            )
        for key, pick in self.choices.items():
            if pick not in want[key]:
                raise TLXError(f"NASA-TLX comparison {key}: {pick!r} is not one of the pair")

    @property
    def weights(self) -> dict[str, int]:
        """w_i: how often subscale i was picked (0-5 each, summing to 15)."""
        w = dict.fromkeys(SUBSCALES, 0)
        for pick in self.choices.values():
            w[pick] += 1
        return w

    @property
    def overall(self) -> float:
        """OW = Σ w_i r_i / 15."""
        w = self.weights
        return sum(w[s] * self.ratings[s] for s in SUBSCALES) / 15.0

    @property
    def raw(self) -> float:
        """The unweighted ("raw TLX") mean of the six ratings."""
        return sum(self.ratings[s] for s in SUBSCALES) / 6.0

    def to_dict(self) -> dict:
        return {
            "ratings": {s: int(self.ratings[s]) for s in SUBSCALES},
            "choices": dict(sorted(self.choices.items())),
            "order": [list(p) for p in self.order],
            "weights": self.weights,
            "overall": self.overall,
        }

    @staticmethod
    def from_dict(d: dict) -> TLXAnswer:
        """The answer of :meth:`to_dict` (TLXError where it is malformed)."""
        if (
            not isinstance(d, dict)
            or not isinstance(d.get("ratings"), dict)
            or not isinstance(d.get("choices"), dict)
        ):
            raise TLXError("a NASA-TLX answer needs the mappings 'ratings' and 'choices'")
        order = tuple(tuple(p) for p in d.get("order", ()))
        return TLXAnswer(dict(d["ratings"]), dict(d["choices"]), order)  # type: ignore[arg-type]
