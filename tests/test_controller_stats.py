"""The experiment's statistics (study/experiment.py): the figures its report leads with.

Checked against their definitions, not against numbers copied from a run: Wilson's endpoints
solve his quadratic, the Student-t interval covers the mean 95 % of the time, and the
completion-time change of a known ratio comes back as that ratio.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from vlink.study.episode import EpisodeResult
from vlink.study.experiment import (
    Condition,
    mean_ci,
    relative_change,
    summarize,
    wilson,
)

Z = float(stats.norm.ppf(0.975))


def _hand_wilson(k: int, n: int, z: float) -> tuple[float, float]:
    """The closed form vlink computed by hand before scipy's binomtest served it."""
    ph = k / n
    den = 1 + z * z / n
    mid = (ph + z * z / (2 * n)) / den
    half = z * np.sqrt(ph * (1 - ph) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


@pytest.mark.parametrize(("k", "n"), [(0, 10), (1, 10), (5, 10), (9, 10), (10, 10), (3, 200)])
def test_wilson_is_the_closed_form(k: int, n: int) -> None:
    np.testing.assert_allclose(wilson(k, n), _hand_wilson(k, n, Z), rtol=0, atol=1e-12)


@pytest.mark.parametrize(("k", "n"), [(0, 10), (1, 10), (5, 10), (9, 10), (10, 10), (3, 200)])
def test_wilson_endpoints_solve_the_score_equation(k: int, n: int) -> None:
    """Wilson's interval is {p : (k/n − p)² ≤ z² p (1 − p) / n}: both ends are its roots."""
    lo, hi = wilson(k, n)
    ph = k / n
    for p in (lo, hi):
        assert (ph - p) ** 2 == pytest.approx(Z * Z * p * (1 - p) / n, abs=1e-12)
    assert lo <= ph <= hi
    if k == 0:  # the closed forms at the edges
        assert lo == 0.0 and hi == pytest.approx(Z * Z / (n + Z * Z))
    if k == n:
        assert hi == pytest.approx(1.0) and lo == pytest.approx(n / (n + Z * Z))


def test_wilson_without_episodes_is_the_whole_range() -> None:
    assert wilson(0, 0) == (0.0, 1.0)


def test_mean_interval_covers_the_mean_95_percent_of_the_time() -> None:
    """Student's t with n − 1 degrees of freedom: coverage 0.95 even for 5 episodes (a normal
    quantile would give 0.88 there)."""
    rng = np.random.default_rng(0)
    trials, hits = 4000, 0
    for _ in range(trials):
        x = rng.normal(3.0, 0.5, size=5)
        m, lo, hi = mean_ci(x)
        assert m == pytest.approx(x.mean())
        hits += lo <= 3.0 <= hi
    # binomial standard error of the coverage over 4000 trials: 0.0034
    assert abs(hits / trials - 0.95) < 0.012


def test_mean_interval_needs_two_values() -> None:
    assert mean_ci([]) == (None, None, None)
    assert mean_ci([2.0]) == (2.0, None, None)


def _result(op: str, avoid: bool, index: int, t: float | None, collided: bool = False):
    return EpisodeResult(
        operator=op, avoidance=avoid, perception="oracle", seed=0, index=index, goal="g",
        obstacle_radius_m=0.05, success=t is not None, collided=collided,
        completion_time_s=t, min_tool_obstacle_m=0.1, min_link_obstacle_m=0.08,
        path_length_m=1.0, active_time_s=0.5, peak_force_n=2.0,
        max_orientation_err_deg=0.1, max_speed_ratio=1.0, active_distance_dev_mm=0.0,
        commands_rejected=0, outcome="reached" if t is not None else "timeout",
    )  # fmt: skip


WITH, WITHOUT = Condition("direct", True), Condition("direct", False)


def test_relative_change_of_a_known_ratio() -> None:
    """Every 'with' time 1.2 x its 'without' time: +0.2, and every bootstrap resample too.
    Episodes that failed in either condition are not paired."""
    rng = np.random.default_rng(1)
    base = rng.uniform(4.0, 9.0, size=12)
    results = [_result("direct", False, i, float(t)) for i, t in enumerate(base)]
    results += [_result("direct", True, i, float(1.2 * t)) for i, t in enumerate(base)]
    results += [_result("direct", True, 12, 100.0), _result("direct", False, 12, None)]
    ch = relative_change(results, WITH, WITHOUT)
    assert ch["paired_episodes"] == 12
    assert ch["relative_change"] == pytest.approx(0.2)
    assert ch["ci95"] == pytest.approx((0.2, 0.2))
    assert ch["mean_with_s"] == pytest.approx(1.2 * base.mean())
    # and the other way round: shorter with avoidance is a negative change
    back = relative_change(results, WITHOUT, WITH)
    assert back["relative_change"] == pytest.approx(1 / 1.2 - 1)


def test_relative_change_interval_brackets_a_noisy_ratio() -> None:
    rng = np.random.default_rng(2)
    base = rng.uniform(4.0, 9.0, size=40)
    noisy = 1.1 * base * rng.normal(1.0, 0.05, size=40)
    results = [_result("direct", False, i, float(t)) for i, t in enumerate(base)]
    results += [_result("direct", True, i, float(t)) for i, t in enumerate(noisy)]
    ch = relative_change(results, WITH, WITHOUT)
    lo, hi = ch["ci95"]
    assert lo < ch["relative_change"] < hi
    assert lo < 0.1 < hi and hi - lo < 0.05


def test_the_bca_interval_agrees_with_the_percentile_bootstrap_where_it_should() -> None:
    """On many pairs with a near-symmetric ratio, BCa and the plain percentile bootstrap
    (what vlink computed by hand before) agree to a fraction of the interval's width."""
    rng = np.random.default_rng(3)
    base = rng.uniform(4.0, 9.0, size=400)
    noisy = 1.1 * base * rng.normal(1.0, 0.05, size=400)
    results = [_result("direct", False, i, float(t)) for i, t in enumerate(base)]
    results += [_result("direct", True, i, float(t)) for i, t in enumerate(noisy)]
    lo, hi = relative_change(results, WITH, WITHOUT)["ci95"]
    boot = np.random.default_rng(7).integers(0, 400, size=(4000, 400))
    rels = noisy[boot].mean(axis=1) / base[boot].mean(axis=1) - 1.0
    plo, phi = np.percentile(rels, [2.5, 97.5])
    width = phi - plo
    assert abs(lo - plo) < 0.1 * width and abs(hi - phi) < 0.1 * width


def test_relative_change_without_pairs() -> None:
    results = [_result("direct", False, 0, 5.0), _result("direct", True, 1, 6.0)]
    ch = relative_change(results, WITH, WITHOUT)
    assert ch["paired_episodes"] == 0 and ch["relative_change"] is None


def test_summary_rows_count_and_intervals() -> None:
    results = [_result("direct", True, i, 5.0 + i) for i in range(4)]
    results += [_result("direct", True, 4, None, collided=True)]
    results += [_result("direct", False, i, 6.0, collided=i < 3) for i in range(5)]
    rows = {r["condition"]: r for r in summarize(results, [WITH, WITHOUT])}
    w, wo = rows[WITH.label], rows[WITHOUT.label]
    assert (w["episodes"], w["successes"], w["collisions"]) == (5, 4, 1)
    assert w["success_rate"] == 0.8 and w["success_ci95"] == wilson(4, 5)
    assert w["collision_ci95"] == wilson(1, 5)
    m, lo, hi = mean_ci([5.0, 6.0, 7.0, 8.0])  # the failed episode has no time
    assert w["completion_time_mean_s"] == m == 6.5
    assert w["completion_time_ci95_s"] == (lo, hi)
    assert (wo["collisions"], wo["collision_rate"]) == (3, 0.6)
