"""The captions of ``vlink val``'s error sheet say in words what each error is."""

from __future__ import annotations

import pytest

from vlink.training.failures import FP_KINDS, MISS_KINDS, FalsePositive, Miss, caption

BOX = (10.0, 10.0, 30.0, 30.0)


def _fp(kind: str, other: str | None = "blue_ball") -> FalsePositive:
    return FalsePositive(0, "0.png", "red_ball", 0.43, BOX, kind, other, 0.3)


def _miss(kind: str, best: float = 0.0, other: str | None = None) -> Miss:
    return Miss(0, "0.png", "red_ball", BOX, 300.0, 1.0, kind, other, best)


def test_a_missed_ball_says_whether_it_was_found_below_the_threshold_or_not_at_all():
    assert caption(_miss("missed", 0.0), 0.25) == "missed red (100% seen)\nnot found at all"
    assert caption(_miss("missed", 0.12), 0.25) == "missed red (100% seen)\nfound at 0.12 < 0.25"
    assert caption(_miss("class", other="blue_ball"), 0.25).endswith("taken for blue")


def test_a_false_positive_names_its_class_score_and_what_it_sat_on():
    assert caption(_fp("background", None), 0.25) == "false red, score 0.43\non no ball"
    assert caption(_fp("class"), 0.25) == "false red, score 0.43\non a blue ball"


@pytest.mark.parametrize(
    "error", [_fp(k) for k in FP_KINDS] + [_miss(k, other="blue_ball") for k in MISS_KINDS]
)
def test_every_kind_has_two_short_lines_with_no_bare_percent_or_zero(error):
    lines = caption(error, 0.25).split("\n")
    assert len(lines) == 2 and all(len(line) <= 26 for line in lines), lines
    assert "_ball" not in "".join(lines) and not lines[1].endswith(("0.00", "%"))
