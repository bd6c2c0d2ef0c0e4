"""Fast known-answer tests of what the controller believes of the obstacles
(:mod:`vlink.controller.beliefs`) and of the whole-arm damper QP
(:mod:`vlink.controller.whole_arm`): no simulator, no episodes.

The filter runs on a small synthetic arm whose geometry is exact in binary floating point
(dyadic lengths), so that clearances, damper right-hand sides and bounds come out exactly
and every boundary (``<`` against ``<=``) is tested at its value. One test runs the real
arm model's capsules and Jacobians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from vlink.controller.beliefs import Beliefs, ObstacleBook
from vlink.controller.capsules import LinkCapsule
from vlink.controller.clearance import Balls, clearances, rows
from vlink.controller.config import ArmConfig, ControllerConfig, WholeArmConfig
from vlink.controller.perception import ObstacleEstimate
from vlink.controller.whole_arm import WholeArmFilter, solve_qp

# -- beliefs ------------------------------------------------------------------------------
WA = WholeArmConfig(
    sigma_gain=3.0,
    age_speed=0.0625,
    speed_uncertainty=0.5,
    max_inflation_m=0.75,
    max_extrapolation_s=0.5,
    unknown_radius_m=0.1,
)
CFG = ControllerConfig(threshold_m=0.25, stale_after_s=0.25, whole_arm=WA)  # 2d = 0.5 m
FAR = np.array([10.0, 10.0, 10.0])  # a tool point away from every obstacle


def est(c, r=0.05, stamp=0.0, sigma=0.0, v=(0.0, 0.0, 0.0), track=None) -> ObstacleEstimate:
    return ObstacleEstimate(np.asarray(c), r, stamp, sigma, np.asarray(v), track)


def fresh_u(sigma: float, v, age: float) -> float:
    """The module docstring's u = k_σ σ + (σ_v + η |v|) a, for CFG."""
    return WA.sigma_gain * sigma + (WA.age_speed + WA.speed_uncertainty * np.linalg.norm(v)) * age


def test_an_empty_list_believes_nothing() -> None:
    seen = ObstacleBook(CFG).believe([], 1.0, FAR)
    assert seen.obs == {} and seen.stale_near is False and seen.stale == []
    assert len(seen.balls) == 0 and seen.balls.centers.shape == (0, 3)
    default = Beliefs({}, False)
    assert default.stale == [] and len(default.balls) == 0


def test_a_fresh_estimate_is_extrapolated_over_its_age() -> None:
    c, v = np.array([1.0, 2.0, 3.0]), np.array([0.5, -0.25, 0.125])
    seen = ObstacleBook(CFG).believe([est(c, 0.05, 1.0, 0.01, v)], 1.125, FAR)
    c_now = c + v * 0.125
    assert list(seen.obs) == [0]
    np.testing.assert_allclose(seen.obs[0][0], c_now, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(seen.obs[0][1], v)
    assert seen.stale_near is False and seen.stale == []
    b = seen.balls
    np.testing.assert_allclose(b.centers, [c_now], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(b.radii, [0.05])
    np.testing.assert_array_equal(b.velocities, [v])
    np.testing.assert_allclose(b.inflation, [fresh_u(0.01, v, 0.125)], rtol=1e-13)


def test_an_estimate_from_the_future_has_age_zero() -> None:
    c, v = np.array([1.0, 0.0, 0.0]), np.array([0.5, 0.0, 0.0])
    seen = ObstacleBook(CFG).believe([est(c, 0.05, 2.0, 0.01, v)], 1.0, FAR)
    np.testing.assert_array_equal(seen.obs[0][0], c)
    np.testing.assert_allclose(seen.balls.inflation, [3.0 * 0.01], rtol=1e-15)


def test_extrapolation_stops_at_max_extrapolation_s_while_u_keeps_ageing() -> None:
    cfg = ControllerConfig(threshold_m=0.25, stale_after_s=5.0, whole_arm=WA)
    v = np.array([0.5, 0.0, 0.0])
    seen = ObstacleBook(cfg).believe([est((0.0, 0.0, 0.0), 0.05, 0.0, 0.0, v)], 2.0, FAR)
    np.testing.assert_allclose(seen.obs[0][0], [0.25, 0.0, 0.0], rtol=0, atol=1e-15)
    assert seen.balls.inflation[0] == pytest.approx((0.0625 + 0.5 * 0.5) * 2.0, rel=1e-14)


@pytest.mark.parametrize(
    ("t", "expect_c", "expect_u"),
    [
        # age 0.375 (stale, under the 0.5 s cap): seen at 1, extrapolated to 1.1875
        (0.375, 1.09375, (0.0625 + 0.25) * 0.375 + 0.09375),
        # age 0.75: extrapolated only to 1.25 (the cap), the sphere round 1.125
        (0.75, 1.125, (0.0625 + 0.25) * 0.75 + 0.125),
    ],
)
def test_a_stale_estimate_is_the_sphere_round_its_segment(t, expect_c, expect_u) -> None:
    v = np.array([0.5, 0.0, 0.0])
    seen = ObstacleBook(CFG).believe([est((1.0, 0.0, 0.0), 0.05, 0.0, 0.0, v)], t, FAR)
    np.testing.assert_allclose(seen.obs[0][0], [expect_c, 0.0, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(seen.obs[0][1], v)
    assert seen.balls.inflation[0] == pytest.approx(expect_u, rel=1e-14)
    assert seen.stale_near is False and seen.stale == []  # far from the tool


def test_staleness_starts_strictly_after_stale_after_s() -> None:
    c, v = np.array([1.0, 0.0, 0.0]), np.array([0.5, 0.0, 0.0])
    at = ObstacleBook(CFG).believe([est(c, 0.05, 1.0, 0.0, v)], 1.25, FAR)  # age 0.25 exactly
    np.testing.assert_allclose(at.obs[0][0], [1.125, 0.0, 0.0], rtol=0, atol=1e-15)
    assert at.balls.inflation[0] == pytest.approx(fresh_u(0.0, v, 0.25), rel=1e-14)
    t = 1.25 + 2.0**-20
    past = ObstacleBook(CFG).believe([est(c, 0.05, 1.0, 0.0, v)], t, FAR)
    half = 0.5 * 0.5 * (t - 1.0)
    assert past.obs[0][0][0] == pytest.approx(1.0 + half, abs=1e-15)
    assert past.balls.inflation[0] == pytest.approx(fresh_u(0.0, v, t - 1.0) + half, rel=1e-13)


@pytest.mark.parametrize(
    ("c", "v", "t", "p", "near"),
    [
        ((0.5, 0.0, 0.0), (1.0, 0.0, 0.0), 0.375, (0.0, 0.0, 0.0), False),  # seen at 2d exactly
        ((0.5 - 2.0**-20, 0.0, 0.0), (1.0, 0.0, 0.0), 0.375, (0.0, 0.0, 0.0), True),
        ([2, 0, 0], [-3, 0, 0], 0.5, (0.25, 0.0, 0.0), True),  # believed 0.25 from the tool
        ((0.5, 0.0, 0.0), (4.0, 0.0, 0.0), 0.5, (0.25, 0.0, 0.0), True),  # seen 0.25 from it
        ((2.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, (0.25, 0.0, 0.0), False),
    ],
)
def test_a_stale_estimate_is_near_within_2d_of_where_it_was_seen_or_is_believed(
    c, v, t, p, near
) -> None:
    seen = ObstacleBook(CFG).believe([est(c, 0.05, 0.0, 0.0, v)], t, np.array(p))
    assert seen.stale_near is near
    c0 = np.asarray(c, dtype=np.float64)
    c_ext = c0 + np.asarray(v, dtype=np.float64) * min(t, WA.max_extrapolation_s)
    if near:
        assert len(seen.stale) == 2
        np.testing.assert_array_equal(seen.stale[0], c0)
        np.testing.assert_allclose(seen.stale[1], c_ext, rtol=0, atol=1e-15)
        assert seen.stale[0].dtype == np.float64
    else:
        assert seen.stale == []
    assert seen.obs[0][1].dtype == np.float64 and seen.balls.velocities.dtype == np.float64
    np.testing.assert_allclose(seen.obs[0][0], 0.5 * (c0 + c_ext), rtol=0, atol=1e-15)


def test_a_fresh_estimate_by_the_tool_is_not_stale_near() -> None:
    seen = ObstacleBook(CFG).believe([est((0.1, 0.0, 0.0), 0.05, 0.0)], 0.125, np.zeros(3))
    assert seen.stale_near is False and seen.stale == []


@pytest.mark.parametrize(
    ("r", "radius"),
    [
        (None, 0.1),
        (math.nan, 0.1),
        (math.inf, 0.1),
        (0.0, 0.1),
        (-0.125, 0.1),
        (0.5, 0.5),
        (1.5, 1.5),
    ],
)
def test_a_radius_that_is_not_positive_and_finite_is_the_unknown_radius(r, radius) -> None:
    seen = ObstacleBook(CFG).believe([est((1.0, 0.0, 0.0), r, 0.0)], 0.0, FAR)
    assert seen.balls.radii[0] == radius


def test_u_is_capped_at_max_inflation_m() -> None:
    seen = ObstacleBook(CFG).believe([est((1.0, 0.0, 0.0), 0.05, 0.0, 1.0)], 0.0, FAR)
    assert seen.balls.inflation[0] == WA.max_inflation_m


@pytest.mark.parametrize("sigma", [math.nan, math.inf])
def test_a_non_finite_sigma_counts_as_zero(sigma) -> None:
    v = np.array([0.5, 0.0, 0.0])
    seen = ObstacleBook(CFG).believe([est((1.0, 0.0, 0.0), 0.05, 0.0, sigma, v)], 0.125, FAR)
    assert seen.balls.inflation[0] == pytest.approx(fresh_u(0.0, v, 0.125), rel=1e-14)


@pytest.mark.parametrize("v", [(0.5, 0.0), (0.5, math.nan, 0.0), (math.inf, 0.0, 0.0)])
def test_a_broken_velocity_is_zero(v) -> None:
    seen = ObstacleBook(CFG).believe([est((1.0, 0.0, 0.0), 0.05, 0.0, 0.0, v)], 0.125, FAR)
    np.testing.assert_array_equal(seen.obs[0][0], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(seen.obs[0][1], np.zeros(3))
    assert seen.balls.inflation[0] == pytest.approx(0.0625 * 0.125, rel=1e-14)


def test_keys_are_track_ids_or_list_positions_in_list_order() -> None:
    obstacles = [
        est((1.0, 0.0, 0.0), 0.25, track=7),
        est((2.0, 0.0, 0.0), 0.5),
        est((3.0, 0.0, 0.0), 0.75, track=3),
    ]
    seen = ObstacleBook(CFG).believe(obstacles, 0.0, FAR)
    assert list(seen.obs) == [7, 1, 3]
    np.testing.assert_array_equal(seen.balls.centers[:, 0], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(seen.balls.radii, [0.25, 0.5, 0.75])
    assert seen.balls.centers.shape == (3, 3) and seen.balls.velocities.shape == (3, 3)
    assert seen.balls.inflation.shape == (3,)


def test_a_key_never_seen_well_is_skipped_and_the_rest_kept() -> None:
    obstacles = [est((math.nan, 0.0, 0.0)), est((2.0, 0.0, 0.0), 0.5)]
    seen = ObstacleBook(CFG).believe(obstacles, 0.0, FAR)
    assert list(seen.obs) == [1] and len(seen.balls) == 1
    broken_only = ObstacleBook(CFG).believe([est((math.nan, 0.0, 0.0))], 0.0, FAR)
    assert broken_only.obs == {} and broken_only.balls.centers.shape == (0, 3)


def test_a_broken_estimate_is_its_own_tracks_last_good_one_aged() -> None:
    book = ObstacleBook(CFG)
    v5, v6 = np.array([0.5, 0.0, 0.0]), np.array([0.0, -0.5, 0.0])
    book.believe(
        [est((1.0, 0.0, 0.0), 0.25, 0.0, 0.0, v5, 5), est((0.0, 2.0, 0.0), 0.5, 0.0, 0.0, v6, 6)],
        0.0,
        FAR,
    )
    broken = [est((math.nan, 0.0, 0.0), track=5), est((0.0, 0.0, 0.0), stamp=math.nan, track=6)]
    seen = book.believe([*broken, est((math.nan, 0.0, 0.0), track=7)], 0.125, FAR)
    assert list(seen.obs) == [5, 6]
    np.testing.assert_allclose(seen.obs[5][0], [1.0625, 0.0, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(seen.obs[6][0], [0.0, 1.9375, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(seen.balls.radii, [0.25, 0.5])


@pytest.mark.parametrize(
    "bad",
    [
        est((math.nan, 0.0, 0.0)),
        est((0.0, math.inf, 0.0)),
        est((0.0, 0.0)),
        ObstacleEstimate([None, 0.0, 0.0], 0.05, 0.0),  # type: ignore[arg-type]
        est((0.0, 0.0, 0.0), stamp=math.nan),
        est((0.0, 0.0, 0.0), stamp=math.inf),
        est((0.0, 0.0, 0.0), stamp=None),  # type: ignore[arg-type]
        est((0.0, 0.0, 0.0), stamp="0.0"),  # type: ignore[arg-type]
    ],
)
def test_good_replaces_a_broken_estimate_by_the_last_good_one_of_its_key(bad) -> None:
    book = ObstacleBook(CFG)
    assert book.good(4, bad) is None
    first = est((1.0, 0.0, 0.0), stamp=1)  # an int stamp is a number
    assert book.good(4, first) is first
    assert book.last_good == {4: first}
    assert book.good(4, bad) is first
    assert book.good(9, bad) is None
    book.reset()
    assert book.last_good == {} and book.good(4, bad) is None


def test_reset_forgets_the_last_good_ones() -> None:
    book = ObstacleBook(CFG)
    book.believe([est((1.0, 0.0, 0.0), track=2)], 0.0, FAR)
    book.reset()
    assert book.believe([est((math.nan, 0.0, 0.0), track=2)], 0.1, FAR).obs == {}


def test_beliefs_do_not_depend_on_the_stale_policy() -> None:
    """``stale_policy`` acts in the controller's step; the beliefs are the same."""
    stop = ControllerConfig(threshold_m=0.25, stale_after_s=0.25, whole_arm=WA, stale_policy="stop")
    obstacles = [est((0.5, 0.0, 0.0), 0.05, 0.0, 0.0, (1.0, 0.0, 0.0))]
    a = ObstacleBook(CFG).believe(obstacles, 0.375, np.zeros(3))
    b = ObstacleBook(stop).believe(obstacles, 0.375, np.zeros(3))
    assert a.stale_near == b.stale_near
    np.testing.assert_array_equal(a.obs[0][0], b.obs[0][0])
    np.testing.assert_array_equal(a.balls.inflation, b.balls.inflation)


# -- solve_qp -----------------------------------------------------------------------------
WIDE = np.full(2, 10.0)


def test_solve_qp_inactive_constraint_gives_the_free_minimum() -> None:
    x = solve_qp(np.diag([2.0, 4.0]), np.array([-2.0, -4.0]), np.array([[1.0, 1.0]]),
                 np.array([5.0]), -WIDE, WIDE)  # fmt: skip
    np.testing.assert_allclose(x, [1.0, 1.0], rtol=0, atol=1e-12)
    assert x.shape == (2,) and x.dtype == np.float64


def test_solve_qp_active_constraint_projects_onto_it() -> None:
    x = solve_qp(np.eye(2), np.array([-2.0, -1.0]), np.array([[1.0, 1.0]]), np.array([1.0]),
                 -WIDE, WIDE)  # fmt: skip
    np.testing.assert_allclose(x, [1.0, 0.0], rtol=0, atol=1e-12)


def test_solve_qp_keeps_asymmetric_bounds() -> None:
    x = solve_qp(np.eye(2), np.array([-3.0, 3.0]), np.array([[0.0, 1.0]]), np.array([5.0]),
                 np.array([-1.0, -2.0]), np.array([2.0, 1.0]))  # fmt: skip
    np.testing.assert_allclose(x, [2.0, -2.0], rtol=0, atol=1e-12)
    x = solve_qp(np.eye(2), np.array([3.0, -3.0]), np.array([[0.0, 1.0]]), np.array([5.0]),
                 np.array([-1.0, -2.0]), np.array([2.0, 1.0]))  # fmt: skip
    np.testing.assert_allclose(x, [-1.0, 1.0], rtol=0, atol=1e-12)


def test_solve_qp_is_none_where_infeasible() -> None:
    G, h = np.array([[1.0, 0.0]]), np.array([-5.0])
    assert solve_qp(np.eye(2), np.zeros(2), G, h, np.array([-1.0, -1.0]), WIDE) is None


# -- the whole-arm filter on a synthetic arm ----------------------------------------------
@dataclass(frozen=True)
class Pose:
    rotation: np.ndarray
    translation: np.ndarray


@dataclass
class ToyArm:
    """Two vertical capsules (joints 1 and 2: at the origin and at y = 2 m), three joints:
    joint 1's capsule moves along x with q̇_0, joint 2's with q̇_1; q̇_2 moves no capsule."""

    capsules: tuple
    qd_max: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray


RHO = 0.0625  # capsule radius [m]
R_BALL = 0.125
INFL = 0.0625
TOY = ToyArm(
    (
        LinkCapsule("a", 1, np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0]), RHO),
        LinkCapsule("b", 2, np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0]), RHO),
    ),
    qd_max=np.array([1.0, 1.5, 2.0]),
    q_min=np.full(3, -2.0),
    q_max=np.full(3, 2.0),
)
TOY_WA = WholeArmConfig(
    margin_m=0.03125,
    influence_m=0.125,
    approach_speed=0.25,
    orientation_weight=2.0,
    nullspace_weight=0.5,
)
DS, DI = TOY_WA.margin_m + INFL, TOY_WA.influence_m + INFL  # 0.09375, 0.1875
DELTA, DT = 0.0625, 0.25
OMI = [Pose(np.eye(3), np.zeros(3)), Pose(np.eye(3), np.zeros(3)),
       Pose(np.eye(3), np.array([0.0, 2.0, 0.0]))]  # fmt: skip
JJ = [np.zeros((6, 3)), np.zeros((6, 3)), np.zeros((6, 3))]
JJ[1][0, 0] = 1.0
JJ[2][0, 1] = 1.0
J_DIAG = np.vstack([np.eye(3), np.zeros((3, 3))])  # H = 1.5 I: the joints decouple


def toy_filter() -> WholeArmFilter:
    return WholeArmFilter(TOY, TOY_WA, DELTA)  # type: ignore[arg-type]


def ball_at(d, v=(0.0, 0.0, 0.0), infl=INFL, y=0.0) -> tuple:
    """(centre, radius, velocity, inflation) of a ball on +x at clearance d of the capsule at y."""
    return (np.array([RHO + R_BALL + d, y, 0.0]), R_BALL, np.asarray(v, dtype=np.float64), infl)


def balls(*bs) -> Balls:
    return Balls(np.array([b[0] for b in bs]), np.array([b[1] for b in bs]),
                 np.array([b[2] for b in bs]), np.array([b[3] for b in bs]))  # fmt: skip


def damper_h(d: float, nv: float = 0.0, ds: float = DS, di: float = DI) -> float:
    """The module docstring's right-hand side ξ (d − d_s)/(d_i − d_s) − n·v_b."""
    return TOY_WA.approach_speed * (d - ds) / (di - ds) - nv


def run_toy(qd, bs: Balls, q=(0.0, 0.0, 0.0), J=J_DIAG):
    return toy_filter()(np.asarray(q, dtype=np.float64), qd, J, OMI, JJ, bs, DT)


def test_no_balls_pass_the_command_unchanged() -> None:
    qd = np.array([0.5, -0.25, 0.375])
    res = run_toy(qd, Balls.empty())
    assert res.qdot is qd and res.binding is False and res.relaxed is False
    assert res.min_clearance_m == math.inf and res.closest is None
    assert res.v_lost.shape == (3,) and not np.any(res.v_lost)


def test_balls_beyond_the_influence_distance_pass_the_command_unchanged() -> None:
    qd = np.array([0.75, 0.0, 0.0])  # the link runs at the ball
    res = run_toy(qd, balls(ball_at(0.5)))
    assert res.qdot is qd and res.binding is False and res.relaxed is False
    assert res.min_clearance_m == 0.5 and res.closest == (0, 0)
    assert res.v_lost.shape == (3,) and not np.any(res.v_lost)


def test_a_pair_exactly_at_the_influence_distance_is_not_constrained() -> None:
    qd = np.array([0.75, 0.0, 0.0])
    res = run_toy(qd, balls(ball_at(DI)))
    assert res.qdot is qd and res.binding is False and res.min_clearance_m == DI
    d = DI - 2.0**-12
    inside = run_toy(qd, balls(ball_at(d)))
    assert inside.binding is True
    assert inside.qdot[0] == pytest.approx(damper_h(d), abs=1e-12)


def test_an_approaching_link_is_slowed_to_the_damper_exactly() -> None:
    qd = np.array([0.5, -0.25, 0.375])
    d, v = 0.125, (-0.125, 0.0, 0.0)  # the ball comes at the link: n·v_b = 0.125
    h = damper_h(d, 0.125)  # < 0: the link has to back off
    res = run_toy(qd, balls(ball_at(d, v)))
    assert res.binding is True and res.relaxed is False
    np.testing.assert_allclose(res.qdot, [h, -0.25, 0.375], rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.v_lost, [0.5 - h, 0.0, 0.0], rtol=0, atol=1e-12)
    assert res.v_lost.shape == (3,)
    assert res.min_clearance_m == d and res.closest == (0, 0)


def test_a_link_inside_the_margin_is_asked_to_open_again() -> None:
    res = run_toy(np.zeros(3), balls(ball_at(0.0625)))  # d < d_s = 0.09375
    h = damper_h(0.0625)
    assert h < 0 and res.binding is True
    np.testing.assert_allclose(res.qdot, [h, 0.0, 0.0], rtol=0, atol=1e-12)


def test_the_cost_is_the_tools_twist_plus_the_nullspace_weight() -> None:
    J = np.random.default_rng(3).normal(0.0, 1.0, (6, 3))
    qd = np.array([0.5, -0.25, 0.375])
    d = 0.125
    h = damper_h(d)
    res = run_toy(qd, balls(ball_at(d)), J=J)
    H = J[:3].T @ J[:3] + 2.0 * J[3:].T @ J[3:] + 0.5 * np.eye(3)
    g = np.array([1.0, 0.0, 0.0])
    Hg = np.linalg.solve(H, g)
    x = qd - Hg * (g @ qd - h) / (g @ Hg)  # the KKT point of the one active row
    assert np.all(np.abs(x) < TOY.qd_max)  # no bound active
    np.testing.assert_allclose(res.qdot, x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(res.v_lost, J[:3] @ (qd - x), rtol=0, atol=1e-10)


def test_the_command_is_returned_bit_for_bit_up_to_the_tolerances() -> None:
    h = damper_h(0.125)
    lb1, ub2 = -TOY.qd_max[1], TOY.qd_max[2]
    qd = np.array([h + 1e-12, lb1 - 1e-9, ub2 + 1e-9])
    res = run_toy(qd, balls(ball_at(0.125)))
    assert res.qdot is qd and res.binding is False and res.relaxed is False
    assert not np.any(res.v_lost) and res.v_lost.shape == (3,)
    assert res.min_clearance_m == 0.125 and res.closest == (0, 0)
    over = run_toy(np.array([h + 1e-9, 0.0, 0.0]), balls(ball_at(0.125)))
    assert over.binding is True


@pytest.mark.parametrize(
    ("qd", "clipped"),
    [((0.0, -1.5 - 0.5, 0.0), (0.0, -1.5, 0.0)), ((0.0, 0.0, 2.0 + 0.5), (0.0, 0.0, 2.0))],
)
def test_joint_speeds_are_clipped_to_qd_max(qd, clipped) -> None:
    res = run_toy(np.array(qd), balls(ball_at(0.125)))
    assert res.binding is True and res.relaxed is False
    np.testing.assert_allclose(res.qdot, clipped, rtol=0, atol=1e-12)


def test_joint_speeds_within_qd_max_pass() -> None:
    qd = np.array([0.0, -1.25, 1.25])
    res = run_toy(qd, balls(ball_at(0.125)))
    assert res.qdot is qd and res.binding is False


def test_joints_near_their_range_slow_to_reach_the_band_in_one_step() -> None:
    # joint 1 at 0.125 rad below q_max − δ, joint 2 at 0.125 above q_min + δ: 0.5 rad/s over dt
    q = np.array([0.0, 2.0 - DELTA - 0.125, -2.0 + DELTA + 0.125])
    res = run_toy(np.array([0.0, 1.25, -1.25]), balls(ball_at(0.125)), q=q)
    assert res.binding is True
    np.testing.assert_allclose(res.qdot, [0.0, 0.5, -0.5], rtol=0, atol=1e-12)


def test_joints_inside_the_band_are_stopped_not_pushed_back() -> None:
    q = np.array([0.0, 2.0 - DELTA + 0.03125, -2.0 + DELTA - 0.03125])
    still = np.zeros(3)
    res = run_toy(still, balls(ball_at(0.125)), q=q)
    assert res.qdot is still and res.binding is False
    res = run_toy(np.array([0.0, 0.75, -0.75]), balls(ball_at(0.125)), q=q)
    assert res.binding is True
    np.testing.assert_allclose(res.qdot, np.zeros(3), rtol=0, atol=1e-12)


def test_when_no_motion_meets_the_damper_the_least_violating_one_is_taken() -> None:
    qd = np.array([0.5, -0.25, 0.375])
    d, v = 0.125, (-2.0, 0.0, 0.0)  # h ≈ −1.92 m/s: faster than joint 0's 1 rad/s
    res = run_toy(qd, balls(ball_at(d, v)))
    assert damper_h(d, 2.0) < -TOY.qd_max[0]
    assert res.binding is True and res.relaxed is True
    np.testing.assert_allclose(res.qdot, [-1.0, -0.25, 0.375], rtol=0, atol=1e-7)
    np.testing.assert_allclose(res.v_lost, [1.5, 0.0, 0.0], rtol=0, atol=1e-7)
    assert res.min_clearance_m == d and res.closest == (0, 0)


def test_the_relaxed_problem_keeps_the_rows_it_can_meet() -> None:
    qd = np.array([0.5, 0.75, 0.375])
    d = 0.125
    fast = ball_at(d, (-2.0, 0.0, 0.0))  # by capsule 0: no motion meets it
    still = ball_at(d, y=2.0)  # by capsule 1: met by slowing joint 1 to its damper
    res = run_toy(qd, balls(fast, still))
    assert res.binding is True and res.relaxed is True
    np.testing.assert_allclose(res.qdot, [-1.0, damper_h(d), 0.375], rtol=0, atol=1e-5)


def test_the_relaxed_problem_holds_still_where_even_the_slack_cannot_meet_a_row() -> None:
    G, lb, ub = np.array([[1.0, 0.0]]), np.full(2, -1.0), np.ones(2)
    qd = np.array([0.0, 0.25])
    x = WholeArmFilter._relaxed(np.eye(2), qd, G, np.array([-1e6 - 1.5]), lb, ub)
    assert x.shape == (2,) and not np.any(x)
    x = WholeArmFilter._relaxed(np.eye(2), qd, G, np.array([-1e6 + 0.5]), lb, ub)
    np.testing.assert_allclose(x, [-1.0, 0.25], rtol=0, atol=1e-6)


def test_each_pair_has_its_own_clearance_and_its_balls_inflation() -> None:
    # ball 0 by capsule 1 (at y = 2), ball 1 far off with a larger inflation
    qd = np.array([0.0, 0.75, 0.0])
    d = 0.125
    bs = balls(ball_at(d, y=2.0), (np.array([9.0, 9.0, 0.0]), R_BALL, np.zeros(3), 0.25))
    res = run_toy(qd, bs)
    assert res.closest == (1, 0) and res.min_clearance_m == d
    assert res.binding is True
    np.testing.assert_allclose(res.qdot, [0.0, damper_h(d), 0.0], rtol=0, atol=1e-12)


def test_the_filter_reads_the_joint_margin_it_was_given() -> None:
    filt = toy_filter()
    assert filt.margin == DELTA and filt.capsules is TOY.capsules and filt.cfg is TOY_WA


# -- the real arm -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def arm():
    from vlink.controller.kinematics import ArmModel

    a = ArmConfig()
    model = ArmModel(a.tool_offset, tool_radius=a.tool_radius_m)
    _ = model.capsules
    return model


def test_on_the_real_arm_every_link_keeps_its_damper(arm) -> None:
    wa = ControllerConfig().whole_arm
    filt = WholeArmFilter(arm, wa, np.deg2rad(2.0))
    q = np.asarray(arm.q_home, dtype=np.float64)
    _, _, J, oMi, Jj = arm.joint_kinematics(q)
    rng = np.random.default_rng(11)
    far = Balls(np.array([[3.0, 3.0, 3.0]]), np.array([0.05]), np.zeros((1, 3)), np.zeros(1))
    qd = rng.normal(0.0, 0.3, 7)
    assert filt(q, qd, J, oMi, Jj, far, 0.002).qdot is qd
    acted = 0
    for _ in range(12):
        centre = oMi[int(rng.integers(3, 8))].translation + rng.normal(0.0, 0.06, 3)
        infl = np.array([0.01])
        bs = Balls(centre[None], np.array([0.05]), rng.normal(0.0, 0.1, (1, 3)), infl)
        qd = rng.normal(0.0, 0.5, 7)
        res = filt(q, qd, J, oMi, Jj, bs, 0.002)
        cl = clearances(arm.capsules, oMi, bs)
        assert res.min_clearance_m == cl.distance.min()
        near = np.argwhere(cl.distance < wa.influence_m + infl[0])
        if not len(near):
            assert res.qdot is qd
            continue
        a, nv = rows(arm.capsules, oMi, Jj, cl, near, bs)
        d = cl.distance[near[:, 0], near[:, 1]]
        ds, di = wa.margin_m + infl[0], wa.influence_m + infl[0]
        floor = -wa.approach_speed * (d - ds) / (di - ds)
        assert np.all(np.abs(res.qdot) <= arm.qd_max + 1e-9)
        if not res.relaxed:
            assert np.all(a @ res.qdot - nv >= floor - 1e-8)
        acted += res.binding
    assert acted >= 3
