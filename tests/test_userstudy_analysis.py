"""The study's statistics: the paper's aggregates, paired tests, mixed-model EMMs, report."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from vlink.userstudy.analysis import StudyData, analyze, mean_ci, paired_tests, relative_change
from vlink.userstudy.mixed import fit_emm, study_models
from vlink.userstudy.report import report_markdown
from vlink.userstudy.store import TrialRecord
from vlink.userstudy.tlx import PAIRS, SUBSCALES, TLXAnswer, pair_key


def _rounding_box(without: float, with_: float) -> tuple[float, float]:
    """The relative changes of all means that round (2 decimals) to ``without``, ``with_``."""
    h = 0.005
    return (with_ - h) / (without + h) - 1, (with_ + h) / (without - h) - 1


def test_the_paper_aggregates():
    # completion time 50.64 s -> 46.27 s: the paper says -8.64 %
    t = relative_change(50.64, 46.27)
    assert round(100 * t, 2) == -8.63  # from the rounded means
    lo, hi = _rounding_box(50.64, 46.27)
    assert lo <= -0.0864 <= hi  # the paper's -8.64 % is what unrounded means give
    # NASA-TLX 38.86 -> 27.08: the paper says -30.33 %
    w = relative_change(38.86, 27.08)
    assert round(100 * w, 2) == -30.31
    lo, hi = _rounding_box(38.86, 27.08)
    assert lo <= -0.3033 <= hi
    # both printed to the paper's precision
    assert f"{100 * t:+.1f} %" == "-8.6 %" and f"{100 * w:+.1f} %" == "-30.3 %"


def test_mean_ci_is_student_t():
    x = [44.0, 51.0, 49.5, 57.0, 50.0]
    r = mean_ci(x)
    lo, hi = stats.t.interval(0.95, 4, loc=np.mean(x), scale=stats.sem(x))
    assert r["mean"] == pytest.approx(np.mean(x)) and r["ci"] == pytest.approx([lo, hi])
    assert mean_ci([3.0])["ci"] is None and mean_ci([])["mean"] is None


def test_paired_tests_are_scipys():
    rng = np.random.default_rng(0)
    a = rng.normal(50, 5, 8)
    b = a - 4 + rng.normal(0, 2, 8)
    r = paired_tests(a, b)
    assert r["t_p"] == pytest.approx(stats.ttest_rel(a, b).pvalue)
    assert r["wilcoxon_p"] == pytest.approx(stats.wilcoxon(a, b).pvalue)
    assert paired_tests(a, a)["t_p"] is None  # no difference at all: no test


def _balanced_rows(rng, n_per_group=6, trials=3):
    rows, cell = [], {}
    effects = {
        ("without", "skilled"): 45.0,
        ("with", "skilled"): 41.0,
        ("without", "non-skilled"): 56.0,
        ("with", "non-skilled"): 50.0,
    }
    for g in ("skilled", "non-skilled"):
        for k in range(n_per_group):
            pid = f"{g}-{k}"
            u = rng.normal(0, 4)
            for c in ("without", "with"):
                for _ in range(trials):
                    y = effects[(c, g)] + u + rng.normal(0, 2)
                    rows.append((pid, c, g, y))
                    cell.setdefault((c, g), []).append(y)
    return rows, {k: float(np.mean(v)) for k, v in cell.items()}


def test_emms_of_a_balanced_design_are_the_cell_means():
    rows, cells = _balanced_rows(np.random.default_rng(3))
    m = fit_emm(rows)
    assert "error" not in m and m["converged"]
    assert len(m["emm"]) == 4
    for e in m["emm"]:
        assert e["mean"] == pytest.approx(cells[(e["condition"], e["skill"])], abs=1e-6)
        assert e["ci"][0] < e["mean"] < e["ci"][1]
    assert m["participant_var"] > 1.0  # the participants' offsets (sd 4) are seen
    assert m["fixed"]["with"] == pytest.approx(
        cells[("with", "skilled")] - cells[("without", "skilled")], abs=1e-6
    )


def test_a_model_without_enough_data_says_so():
    assert "error" in fit_emm([("a", "with", "skilled", 1.0)])
    rows = [(f"p{i}", c, "skilled", float(i)) for i in range(4) for c in ("with", "without")]
    m = fit_emm(rows)  # one skill group only: its column dropped, the rest fitted
    assert {e["skill"] for e in m["emm"]} == {"skilled"}


def _study(rng):
    trials, tlx, skill = [], {}, {}
    for k in range(6):
        pid, g = f"P{k}", ("skilled", "non-skilled")[k % 2]
        skill[pid] = g
        for c in ("without", "with"):
            for i in range(3):
                t = 50 + 5 * (g == "non-skilled") - 4 * (c == "with") + rng.normal(0, 2)
                coll = int(c == "without" and rng.random() < 0.4)
                trials.append(
                    TrialRecord(
                        pid, g, c, i, False, "red_ball", i, "human", True, coll, t, 0.05, 0.6
                    )
                )
            r = {s: int(5 * rng.integers(2, 15)) for s in SUBSCALES}
            ch = {pair_key(a, b): (a if rng.random() < 0.5 else b) for a, b in PAIRS}
            tlx[(pid, c)] = TLXAnswer(r, ch)
    return StudyData(("without", "with"), skill, trials, tlx)


def test_analyze_reports_what_the_raw_data_say():
    data = _study(np.random.default_rng(5))
    res = analyze(data)
    tw = [
        np.mean(
            [
                r.completion_time_s
                for r in data.trials
                if r.participant == p and r.condition == "without"
            ]
        )
        for p in data.skill
    ]
    tt = [
        np.mean(
            [
                r.completion_time_s
                for r in data.trials
                if r.participant == p and r.condition == "with"
            ]
        )
        for p in data.skill
    ]
    ch = res["change"]["time"]
    assert ch["relative_change"] == pytest.approx(np.mean(tt) / np.mean(tw) - 1)
    assert ch["t_p"] == pytest.approx(stats.ttest_rel(tw, tt).pvalue)
    ow = [data.tlx[(p, "without")].overall for p in data.skill]
    assert res["tlx"]["without"]["overall"]["all"]["mean"] == pytest.approx(np.mean(ow))
    coll = {(r["condition"], r["group"]): r for r in res["collisions"]}
    n = sum(
        r.collisions
        for r in data.trials
        if r.condition == "without" and data.skill[r.participant] == "skilled"
    )
    assert coll[("without", "skilled")]["collided"] == n
    assert coll[("with", "all")]["collided"] == 0
    models = study_models(data)
    md = report_markdown(res, models)
    assert f"{100 * ch['relative_change']:+.2f} %" in md
    assert "EMM without / non-skilled" in md
