"""``report.md`` of ``vlink run``: the with-vs-without table only where there is one to fill."""

from __future__ import annotations

from vlink.study.experiment import report_markdown

ROW = {
    "condition": "direct, with avoidance", "episodes": 3, "success_rate": 1.0,
    "success_ci95": (0.44, 1.0), "collisions": 0, "collision_rate": 0.0,
    "completion_time_mean_s": 12.5, "completion_time_ci95_s": (11.0, 14.0),
    "min_link_obstacle_m": 0.05,
}  # fmt: skip
CHANGE = {
    "with": "direct, with", "without": "direct, without", "paired_episodes": 3,
    "relative_change": -0.05, "ci95": (-0.1, 0.0),
}  # fmt: skip


def test_one_condition_says_why_there_is_no_comparison_instead_of_an_empty_table():
    text = report_markdown([ROW], [], "vlink run")
    assert "| with | vs without |" not in text
    assert "No with-vs-without comparison" in text
    assert "| direct, with avoidance | 3 |" in text


def test_both_conditions_keep_the_table():
    text = report_markdown([ROW, ROW], [CHANGE], "vlink run")
    assert "| with | vs without | paired episodes |" in text
    assert "| direct, with | direct, without | 3 | -5.00 % [-10, 0] |" in text
    assert "No with-vs-without comparison" not in text
