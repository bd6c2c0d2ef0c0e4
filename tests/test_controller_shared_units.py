"""Fast unit tests of the shared controller (:mod:`vlink.controller.shared`): single steps
and direct calls of its parts, against answers built here independently (eq. 1, eq. 5 with
the W-weighted projection written out with explicit inverses, eq. 6), and every boundary
(``<`` against ``<=``) at its exact value.

The boundary tests put the tool at the origin and the obstacles at dyadic offsets, so that
distances and cosines come out exact in binary floating point (a 3-4-5 triangle gives
cos = 0.6 exactly). No episodes, no simulator: the real arm model is built once.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import vlink.controller.shared as shared
from vlink.controller.clearance import Balls
from vlink.controller.config import ControllerConfig, FeedbackConfig, WholeArmConfig
from vlink.controller.dls import adaptive_damping, dls_inverse, manipulability, orientation_error
from vlink.controller.feedback import damper_force
from vlink.controller.kinematics import ArmModel
from vlink.controller.limits import priority_scale, scale_to_limits, speed_scale
from vlink.controller.perception import ObstacleEstimate
from vlink.controller.shaping import guard_elevation, norm3, tangential_bias
from vlink.controller.shared import SharedController, StepResult
from vlink.controller.virtual_chain import rot_x, rot_z
from vlink.controller.whole_arm import FilterResult, WholeArmFilter
from vlink.errors import InputError

R_DOWN = np.diag([-1.0, 1.0, -1.0])
START = np.array([0.41, -0.41, 0.45])
DT = 1.0 / 512
NO_WA = WholeArmConfig(enabled=False)
X, Y, Z = np.eye(3)
ORIGIN = np.zeros(3)
STILL = np.zeros(3)
TINY = 2.0**-20


def config(**kw) -> ControllerConfig:
    """A config without the whole-arm filter and the bias unless ``kw`` asks for them."""
    base: dict = {"whole_arm": NO_WA, "bias_ratio": 0.0}
    base.update(kw)
    return ControllerConfig(**base)


# a config for the boundary tests: d and the release margin dyadic, cos 0.6 exact
EXACT = config(threshold_m=0.25, release_margin_m=0.125, release_cos=0.6, activate_cos=0.6,
               command_deadband=2.0**-10)  # fmt: skip


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel()


@pytest.fixture(scope="module")
def pose(arm):
    """``(q, p, R, J)`` with the tool at START pointing down."""
    q = arm.solve_ik(START, R_DOWN)
    p, R, J = arm.kinematics(q)
    return q, p, R, J


def controller(arm, q, cfg=None, fb=None, R_des=None, avoidance=True) -> SharedController:
    ctl = SharedController(arm, cfg or config(), fb, avoidance)
    ctl.reset(q, R_des)
    return ctl


def tilted(R: np.ndarray) -> np.ndarray:
    """A held orientation 0.02 rad off R, so that the orientation hold asks for motion."""
    return rot_x(0.02) @ rot_z(-0.01) @ R


def est(c, stamp=0.0, v=STILL, track=None) -> ObstacleEstimate:
    return ObstacleEstimate(np.asarray(c, dtype=float), 0.05, stamp, 0.0, np.asarray(v), track)


def attach(ctl: SharedController, q, p, obs: dict) -> None:
    for key in obs:
        ctl._attach(key, q, p, obs)


def reference(ctl: SharedController, J, twist, lam, obs, p):
    """Eq. (5) written out: ``(J_c, ẋ_c, A, q̇_o, N)`` with W and A inverted explicitly."""
    cfg, m = ctl.cfg, J.shape[1]
    chains = list(ctl.chains.items())
    k = len(chains)
    n, rows = m + 3 * k, 3 * k + (3 if cfg.hold_orientation else 0)
    J_c, x_c = np.zeros((rows, n)), np.zeros(rows)
    for i, (key, ch) in enumerate(chains):
        J_c[3 * i : 3 * i + 3, :m] = J[:3]
        J_c[3 * i : 3 * i + 3, m + 3 * i : m + 3 * i + 3] = ch.jacobian_theta()
        xv = cfg.drift_gain * (obs[key][0] - ch.tip(p)) + obs[key][1]
        if np.linalg.norm(xv) > cfg.drift_max_speed:
            xv = xv * cfg.drift_max_speed / np.linalg.norm(xv)
        x_c[3 * i : 3 * i + 3] = xv
    if cfg.hold_orientation:
        J_c[3 * k :, :m] = J[3:]
        x_c[3 * k :] = twist[3:]
    W = np.zeros((n, n))
    W[:m, :m] = (
        J.T @ J + cfg.arm_metric_reg * np.eye(m) if cfg.arm_metric == "cartesian" else np.eye(m)
    )
    W[m:, m:] = cfg.virtual_weight * np.eye(3 * k)
    W_inv = np.linalg.inv(W)
    A = J_c @ W_inv @ J_c.T + max(lam**2 - cfg.lam_min**2, 0.0) * np.eye(rows)
    J_sharp = W_inv @ J_c.T @ np.linalg.inv(A)
    qdot_d = np.zeros(n)
    qdot_d[:m] = cfg.m_gain * J.T @ np.linalg.solve(J @ J.T + lam**2 * np.eye(6), twist)
    return J_c, x_c, A, qdot_d + J_sharp @ (x_c - J_c @ qdot_d), np.eye(n) - J_sharp @ J_c


# -- construction and reset ---------------------------------------------------------------
def test_the_constructor_keeps_its_configs_and_starts_empty(arm) -> None:
    cfg = config(bias_direction=(0.0, 0.0, 2.0), min_elevation_deg=-30.0,
                 joint_limit_margin_deg=3.0)  # fmt: skip
    fb = FeedbackConfig(damping=(10.0, 20.0, 40.0), f_max=7.0)
    ctl = SharedController(arm, cfg, fb)
    assert ctl.cfg is cfg and ctl.fb is fb and ctl.avoidance is True and ctl.arm is arm
    assert ctl._bias_dir.tolist() == [0.0, 0.0, 1.0]
    assert ctl._min_elev == math.radians(-30.0) and ctl._margin == math.radians(3.0)
    assert ctl._damping_fb.tolist() == [10.0, 20.0, 40.0]
    assert (ctl.R_des == np.eye(3)).all()
    assert ctl.chains == {} and ctl._bias == {} and ctl._stale == [] and len(ctl._balls) == 0
    assert ctl.protect is None  # the whole-arm filter is off in cfg
    default = SharedController(arm)
    assert default.cfg == ControllerConfig() and default.fb == FeedbackConfig()
    assert isinstance(default.protect, WholeArmFilter)
    assert SharedController(arm, avoidance=False).protect is None


def test_reset_holds_the_current_or_the_given_orientation_and_forgets(arm, pose) -> None:
    q, p, R, _ = pose
    ctl = SharedController(arm, config())
    ctl.reset(q)
    np.testing.assert_array_equal(ctl.R_des, R)
    ctl.reset(q, tilted(R).tolist())
    np.testing.assert_array_equal(ctl.R_des, tilted(R))
    ctl.reset(q, [[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert ctl.R_des.dtype == np.float64 and (ctl.R_des == np.eye(3)).all()
    assert ctl.step(q, 0.05 * Y, 0.0, [est(p + 0.17 * Y)], DT).mode == "shared"
    assert ctl.chains and ctl._bias and ctl.book.last_good
    ctl.reset(q)
    assert ctl.chains == {} and ctl._bias == {} and ctl.book.last_good == {}


def _same(a: StepResult, b: StepResult) -> None:
    for name, x in vars(a).items():
        y = getattr(b, name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=name)
        elif isinstance(x, tuple) and x and isinstance(x[0], np.ndarray):
            assert len(x) == len(y)
            for u, w in zip(x, y, strict=True):
                np.testing.assert_array_equal(u, w, err_msg=name)
        else:
            assert x == y, name


def test_a_step_after_reset_is_a_fresh_controllers_step_bit_for_bit(arm, pose) -> None:
    q, p, R, _ = pose
    cfg = ControllerConfig()  # the defaults, whole-arm filter and bias included
    obstacles = [est(p + 0.17 * Y, v=0.01 * X)]
    used = controller(arm, q, cfg, R_des=tilted(R))
    qq = q.copy()
    for k in range(12):
        res = used.step(qq, [0.02, 0.05, 0.0], k * DT, obstacles, DT)
        qq = qq + res.qdot * DT
    assert res.mode == "shared"
    used.reset(q, tilted(R))
    fresh = controller(arm, q, cfg, R_des=tilted(R))
    for k in range(3):
        a = used.step(q, [0.02, 0.05, 0.0], k * DT, obstacles, DT, inspect=True)
        b = fresh.step(q, [0.02, 0.05, 0.0], k * DT, obstacles, DT, inspect=True)
        _same(a, b)
    assert a.mode == "shared"


# -- bad input ------------------------------------------------------------------------------
def test_malformed_joints_or_commands_raise_input_errors(arm, pose) -> None:
    q = pose[0]
    ctl = controller(arm, q)
    with pytest.raises(InputError, match="7 finite joint angles"):
        ctl.step(q[:6], np.zeros(3), 0.0, [], DT)
    bad = q.copy()
    bad[2] = np.nan
    with pytest.raises(InputError, match="finite joint angles"):
        ctl.step(bad, np.zeros(3), 0.0, [], DT)
    with pytest.raises(InputError, match=r"shape \(3,\) or \(6,\)"):
        ctl.step(q, np.zeros(2), 0.0, [], DT)
    with pytest.raises(InputError, match="shape"):
        ctl.step(q, np.zeros(4), 0.0, [], DT)
    a = ctl.step(q, [0.01, 0.02, 0.03], 0.0, [], DT)
    b = ctl.step(q, [0.01, 0.02, 0.03, 9.0, 9.0, 9.0], 0.0, [], DT)
    np.testing.assert_array_equal(a.qdot, b.qdot)  # the angular part is not the operator's


@pytest.mark.parametrize("x", [[np.nan, 0, 0], [0, np.inf, 0, 0, 0, 0], [2e6, 0, 0]])
def test_a_rejected_command_moves_nothing_and_renders_no_force(arm, pose, x) -> None:
    q, p, _, _ = pose
    ctl = controller(arm, q, config(drift_gain=0.0))
    assert ctl.step(q, 0.05 * Y, 0.0, [est(p + 0.17 * Y)], DT).mode == "shared"
    res = ctl.step(q, x, 0.0, [est(p + 0.17 * Y)], DT)
    assert res.command_status == "rejected" and res.mode == "shared"
    assert res.force.tolist() == [0.0, 0.0, 0.0]  # not NaN: no hand velocity is known
    assert not res.twist[:3].any()
    np.testing.assert_allclose(res.qdot, 0.0, atol=1e-12)
    free = controller(arm, q).step(q, x, 0.0, [], DT)
    assert free.command_status == "rejected" and free.mode == "free"
    np.testing.assert_allclose(free.qdot, 0.0, atol=1e-12)


def test_a_clipped_command_moves_the_arm_at_the_limit_and_damps_the_hand(arm, pose) -> None:
    q, p, _, _ = pose
    fb = FeedbackConfig(damping=(2.0, 3.0, 4.0))
    ctl = controller(arm, q, config(k_lin=2.0, command_max_speed=0.25), fb)
    x = np.array([0.0, 0.8, 0.6])
    res = ctl.step(q, x, 0.0, [est(p + 0.17 * Y)], DT)
    assert res.command_status == "clipped" and res.mode == "shared"
    assert res.N is None  # inspect is off by default
    np.testing.assert_allclose(res.twist[:3], 2.0 * 0.25 * x, rtol=1e-15)
    np.testing.assert_array_equal(res.force, -np.array([2.0, 3.0, 4.0]) * x)


# -- free mode ------------------------------------------------------------------------------
def test_a_free_step_is_eq1_with_the_orientation_hold(arm, pose) -> None:
    q, p, R, J = pose
    cfg = config(k_lin=2.0, k_ori=3.0)
    ctl = controller(arm, q, cfg, R_des=tilted(R))
    v = np.array([0.01, -0.02, 0.015])
    res = ctl.step(q, v, 0.0, [est(p + 0.5 * X)], DT)
    e = orientation_error(tilted(R), R)
    lam = adaptive_damping(manipulability(J), cfg.manipulability_w0, cfg.lam_max, cfg.lam_min)
    assert res.lam == lam
    np.testing.assert_array_equal(res.twist, np.r_[2.0 * v, 3.0 * e])
    np.testing.assert_array_equal(res.qdot, dls_inverse(J, lam) @ res.twist)
    np.testing.assert_array_equal(res.p_tool, p)
    np.testing.assert_array_equal(res.R_tool, R)
    np.testing.assert_array_equal(res.J, J)
    assert res.mode == "free" and res.active == () and res.command_status == "ok"
    assert res.force.shape == (3,) and not res.force.any()
    assert res.bias.shape == (3,) and not res.bias.any()
    assert res.ori_err_rad == norm3(e) and res.ori_err_rad > 0.02
    assert res.scale == 1.0 and res.stale is False and res.protected is False
    assert res.locked.dtype == bool and res.locked.shape == (7,) and not res.locked.any()
    assert res.qdot_o is None and res.J_c is None and res.N is None
    assert res.thetas == () and res.tips == ()
    assert res.clearance_m == math.inf and res.closest is None and not res.v_lost.any()


def test_without_avoidance_the_obstacles_are_ignored(arm, pose) -> None:
    q, p, _, J = pose
    cfg = config(stale_policy="stop")
    ctl = controller(arm, q, cfg, avoidance=False)
    res = ctl.step(q, 0.05 * Y, 9.0, [est(p + 0.17 * Y, stamp=0.0)], DT, perceiving=False)
    assert res.mode == "free" and res.stale is False and res.active == () and not res.force.any()
    np.testing.assert_array_equal(res.qdot, dls_inverse(J, res.lam) @ res.twist)
    assert ctl.chains == {}


def test_before_the_first_report_the_arm_waits(arm, pose) -> None:
    q, _, R, _ = pose
    ctl = controller(arm, q, R_des=tilted(R))
    res = ctl.step(q, [0.05, 0.0, 0.0], 0.0, [], DT, perceiving=False)
    assert res.mode == "waiting" and res.scale == 0.0 and res.stale is False
    assert res.qdot.shape == (7,) and not res.qdot.any()
    assert res.locked.dtype == bool and res.locked.shape == (7,) and not res.locked.any()
    assert res.force.shape == (3,) and not res.force.any()
    assert res.command_status == "ok" and res.twist[0] == 0.05


def test_the_free_step_is_scaled_as_a_whole_to_the_speed_limits(arm, pose) -> None:
    q, _, _, J = pose
    ctl = controller(arm, q, config(k_lin=10.0, command_max_speed=5.0))
    res = ctl.step(q, [0.3, -0.2, 0.1], 0.0, [], DT)
    raw = dls_inverse(J, res.lam) @ res.twist
    s = speed_scale(raw, arm.qd_max)
    assert s > 1.5
    assert res.scale == 1.0 / s
    np.testing.assert_array_equal(res.qdot, raw * (1.0 / s))
    assert speed_scale(res.qdot, arm.qd_max) == pytest.approx(1.0, abs=1e-12)


# -- activation and release (direct calls, exact boundaries) -------------------------------
@pytest.mark.parametrize(
    ("c", "v", "v_obs", "shared"),
    [
        (0.25 * X, 0.125 * X, STILL, True),  # on d: attaches
        ((0.25 + TINY) * X, 0.125 * X, STILL, False),  # just beyond d
        (0.125 * Y, [0.125, 0.09375, 0.0], STILL, False),  # cos = 0.6 = activate_cos
        (0.125 * Y, [0.09375, 0.125, 0.0], STILL, True),  # cos = 0.8
        (0.125 * X, 2.0**-10 * X, STILL, False),  # speed = the deadband: not moving
        (0.125 * X, 2.0**-9 * X, STILL, True),
        (0.125 * X, STILL, -0.125 * X, True),  # the obstacle comes at a still tool
        (0.125 * X, STILL, STILL, False),  # nothing moves
        (0.125 * X, -0.125 * X, STILL, False),  # away
        (0.5 * X, 0.125 * X, STILL, False),  # beyond d, towards
        (1e-9 * X, 0.125 * X, STILL, False),  # on the centre: no direction (cos 0)
    ],
)
def test_activation_at_its_boundaries(arm, pose, c, v, v_obs, shared) -> None:
    ctl = controller(arm, pose[0], EXACT)
    assert norm3(np.asarray(c, dtype=float)) in (0.25, 0.25 + TINY, 0.125, 0.5, 1e-9)
    obs = {3: (np.asarray(c, dtype=float), np.asarray(v_obs, dtype=float))}
    ctl._update_chains(obs, ORIGIN, np.asarray(v, dtype=float), pose[0])
    assert list(ctl.chains) == ([3] if shared else [])
    assert list(ctl._bias) == list(ctl.chains)


@pytest.mark.parametrize(
    ("c", "v", "kept"),
    [
        (0.125 * Y, [0.125, -0.09375, 0.0], True),  # cos = -0.6 = -release_cos: kept
        (0.125 * Y, [0.125, -0.1, 0.0], False),  # cos < -0.6: released
        (0.125 * Y, [0.125, 0.0, 0.0], True),  # tangential, cos 0: kept
        (0.125 * Y, [0.125, -0.05, 0.0], True),  # in the band
        (0.125 * Y, -(2.0**-10) * Y, True),  # away at the deadband: not moving
        (0.375 * X, STILL, True),  # d + release margin: kept
        ((0.375 + TINY) * X, STILL, False),  # beyond it: the estimate jumped away
    ],
)
def test_release_at_its_boundaries(arm, pose, c, v, kept) -> None:
    q = pose[0]
    ctl = controller(arm, q, EXACT)
    first = {0: (0.125 * X, STILL)}
    ctl._update_chains(first, ORIGIN, 0.125 * X, q)
    chain = ctl.chains[0]
    ctl._update_chains({0: (np.asarray(c, dtype=float), STILL)}, ORIGIN, np.asarray(v, float), q)
    if kept:
        assert ctl.chains == {0: chain} and ctl.chains[0] is chain and list(ctl._bias) == [0]
    else:
        assert ctl.chains == {} and ctl._bias == {}


def test_an_obstacle_gone_from_the_list_loses_its_chain(arm, pose) -> None:
    q = pose[0]
    ctl = controller(arm, q, EXACT)
    obs = {0: (0.125 * X, STILL), 1: (0.125 * Y, STILL)}
    ctl._update_chains(obs, ORIGIN, 0.125 * (X + Y), q)
    assert list(ctl.chains) == [0, 1]
    kept = ctl.chains[1]
    ctl._update_chains({1: obs[1]}, ORIGIN, STILL, q)
    assert list(ctl.chains) == [1] and ctl.chains[1] is kept and list(ctl._bias) == [1]
    ctl._update_chains({}, ORIGIN, STILL, q)
    assert ctl.chains == {} and ctl._bias == {}


def test_a_chain_points_its_link_of_length_d_at_the_obstacle(arm, pose) -> None:
    q, p, _, _ = pose
    cfg = config(reanchor_rad=0.75, bias_choice="fixed")
    ctl = controller(arm, q, cfg)
    c = p + np.array([0.1, 0.05, -0.02])
    ctl._attach(5, q, p, {5: (c, STILL)})
    ch = ctl.chains[5]
    assert ch.d == cfg.threshold_m and ch.reanchor_rad == 0.75
    np.testing.assert_allclose(ch.tip(p), p + cfg.threshold_m * (c - p) / norm3(c - p), atol=1e-15)
    assert ctl._bias[5] is ctl._bias_dir


@pytest.mark.parametrize(
    ("kw", "roomy"),
    [
        ({"bias_ratio": 0.5}, True),
        ({"bias_ratio": 0.0}, False),
        ({"bias_ratio": 0.5, "bias_choice": "fixed"}, False),
        ({"bias_ratio": 0.5, "whole_arm": NO_WA}, False),
    ],
)
def test_the_bias_side_is_the_roomy_one_only_with_the_filter(arm, pose, monkeypatch, kw, roomy):
    q, p, _, _ = pose
    calls, side = [], np.array([0.0, 0.6, 0.8])

    def fake(arm_, q_, p_, key, centers, balls, d, preferred, elev, margin):
        calls.append((arm_, q_, p_, key, centers, balls, d, preferred, elev, margin))
        return side

    monkeypatch.setattr(shared, "roomy_direction", fake)
    cfg = ControllerConfig(**{"min_elevation_deg": -20.0, "joint_limit_margin_deg": 4.0, **kw})
    ctl = controller(arm, q, cfg)
    balls = Balls.empty()
    ctl._balls = balls
    obs = {2: (p + 0.1 * X, STILL), 7: (p + 0.3 * Y, 0.1 * X)}
    ctl._attach(2, q, p, obs)
    if not roomy:
        assert calls == [] and ctl._bias[2] is ctl._bias_dir
        return
    assert ctl._bias[2] is side
    [(a, qq, pp, key, centers, b, d, pref, elev, margin)] = calls
    assert a is arm and qq is q and pp is p and key == 2 and b is balls
    assert list(centers) == [2, 7] and all(centers[k] is obs[k][0] for k in obs)
    assert d == cfg.threshold_m and pref is ctl._bias_dir
    assert elev == math.radians(-20.0) and margin == math.radians(4.0)


# -- shaping and the command ----------------------------------------------------------------
def test_the_command_is_shaped_by_the_nearest_chains_bias(arm, pose) -> None:
    """Guard, then the bias of the nearest chain's ball (key 1 here, not the first), then
    the guard again: ball 1 sits above the tool, so both guards act."""
    q, p, R, _ = pose
    ctl = controller(arm, q, config(bias_ratio=1.0, bias_choice="fixed", min_elevation_deg=-10.0))
    obs = {0: (p + 0.17 * Y, STILL), 1: (p + np.array([0.09, 0.0, 0.12]), STILL)}
    attach(ctl, q, p, obs)
    ctl._bias[1] = np.array([0.0, 0.6, -0.8])  # partly downwards: the second guard has work
    v = 0.05 * np.array([0.6, 0.0, 0.8]) + 0.004 * np.array([0.8, 0.0, -0.6]) + 0.002 * Y
    g = v
    for k in (0, 1):
        g = guard_elevation(g, p, obs[k][0], ctl._min_elev)
    assert norm3(g - v) > 1e-3
    b = tangential_bias(g, p, obs[1][0], 1.0, ctl._bias[1])
    w = g + b
    for k in (0, 1):
        w = guard_elevation(w, p, obs[k][0], ctl._min_elev)
    assert norm3(b) > 0.01 and norm3(w - (g + b)) > 1e-3
    shaped = ctl._shape(obs, p, v)
    np.testing.assert_array_equal(shaped, w)
    e = orientation_error(tilted(R), R)
    twist, force = ctl._command(obs, p, v, e, 0.4 * Y)
    np.testing.assert_array_equal(twist, np.r_[w, ctl.cfg.k_ori * e])
    np.testing.assert_array_equal(force, damper_force(0.4 * Y, (30.0, 30.0, 30.0), 12.0))
    tangential = np.array([0.0, 0.05, 0.0])  # no bias needed: the guarded command itself
    np.testing.assert_array_equal(ctl._shape(obs, p, tangential), tangential)
    ctl.chains = {}
    twist, force = ctl._command(obs, p, v, e, 0.4 * Y)
    np.testing.assert_array_equal(twist, np.r_[v, 5.0 * e])
    assert force.shape == (3,) and not force.any()


# -- the shared step: eq. (5), the damper, the chains ---------------------------------------
def test_a_shared_step_solves_eq5_and_leaves_the_tip_still(arm, pose) -> None:
    q, p, R, J = pose
    cfg = config(drift_gain=0.0, m_gain=1.5)
    fb = FeedbackConfig(damping=(20.0, 30.0, 40.0))
    ctl = controller(arm, q, cfg, fb, R_des=tilted(R))
    u = np.array([0.0, 0.96, -0.28])  # the ball a little below: no elevation guard
    v = np.array([0.03, 0.05, 0.01])
    res = ctl.step(q, v, 0.0, [est(p + 0.17 * u, track=4)], DT, inspect=True)
    assert res.mode == "shared" and res.active == (4,) and res.stale is False
    assert res.command_status == "ok" and res.protected is False and res.scale == 1.0
    ch = ctl.chains[4]
    obs = {4: (p + 0.17 * u, STILL)}
    theta = res.thetas[0]
    np.testing.assert_array_equal(theta, res.qdot_o[7:] * DT)  # integrated from 0
    np.testing.assert_array_equal(ch.theta, theta)
    ch.theta = np.zeros(3)  # the state the step solved at, for the reference
    J_c, _, _, qdot_o, N = reference(ctl, J, res.twist, res.lam, obs, p)
    assert res.J_c.shape == (6, 10) and res.qdot_o.shape == (10,) and res.N.shape == (10, 10)
    np.testing.assert_allclose(res.J_c, J_c, atol=1e-15)
    np.testing.assert_allclose(res.qdot_o, qdot_o, atol=1e-10)
    np.testing.assert_allclose(res.N, N, atol=1e-9)
    np.testing.assert_allclose(res.J_c @ res.N, 0.0, atol=1e-9)
    np.testing.assert_allclose(res.J_c[:3] @ res.qdot_o, 0.0, atol=1e-12)  # the tip stays
    np.testing.assert_allclose(res.J_c[3:] @ res.qdot_o, res.twist[3:], atol=1e-12)
    np.testing.assert_allclose(res.tips[0], p + 0.175 * u, atol=1e-15)
    tool = J[:3] @ res.qdot
    assert abs(tool @ u) < 1e-12  # the radial part is projected out ...
    v_t = v - (v @ u) * u  # ... the tangential part kept, shrunk by the virtual joints' cost
    assert np.linalg.norm(tool - cfg.m_gain * v_t) < 0.05 * cfg.m_gain * np.linalg.norm(v_t)
    np.testing.assert_array_equal(res.force, -np.array([20.0, 30.0, 40.0]) * v)
    assert res.force @ v < 0 and not res.bias.any()


def test_the_damper_saturates_at_f_max(arm, pose) -> None:
    q, p, _, _ = pose
    ctl = controller(arm, q, config(), FeedbackConfig(damping=(200.0, 200.0, 200.0), f_max=7.0))
    v = np.array([0.0, 0.06, 0.08])
    res = ctl.step(q, v, 0.0, [est(p + 0.17 * Y)], DT)
    assert res.mode == "shared"
    np.testing.assert_allclose(res.force, -7.0 * v / 0.1, rtol=1e-14)


def test_a_shaped_step_reports_the_bias_it_added(arm, pose) -> None:
    q, p, _, _ = pose
    ctl = controller(arm, q, config(bias_ratio=1.0, bias_choice="fixed", k_lin=2.0))
    v = np.array([0.0, 0.05, 0.001])
    res = ctl.step(q, v, 0.0, [est(p + 0.17 * Y)], DT)
    assert res.mode == "shared"
    np.testing.assert_array_equal(res.bias, res.twist[:3] - 2.0 * v)
    assert norm3(res.bias) > 0.05


def test_two_chains_are_stacked_and_both_integrated(arm, pose) -> None:
    q, p, _, J = pose
    ctl = controller(arm, q, config(drift_gain=0.0))
    ests = [est(p + 0.17 * X, track=0), est(p + 0.17 * Y, track=1)]
    res = ctl.step(q, [0.05, 0.02, 0.0], 0.0, ests, DT, inspect=True)
    assert res.mode == "shared" and res.active == (0, 1) and len(res.thetas) == 2
    assert res.J_c.shape == (9, 13)
    np.testing.assert_array_equal(res.thetas[0], res.qdot_o[7:10] * DT)
    np.testing.assert_array_equal(res.thetas[1], res.qdot_o[10:13] * DT)
    np.testing.assert_allclose(res.J_c[:6] @ res.qdot_o, 0.0, atol=1e-12)
    np.testing.assert_allclose(res.tips[1], p + 0.175 * Y, atol=1e-15)
    for ch in ctl.chains.values():
        ch.theta = np.zeros(3)
    obs = {0: (p + 0.17 * X, STILL), 1: (p + 0.17 * Y, STILL)}
    J_c, _, _, qdot_o, _ = reference(ctl, J, res.twist, res.lam, obs, p)
    np.testing.assert_allclose(res.J_c, J_c, atol=1e-15)
    np.testing.assert_allclose(res.qdot_o, qdot_o, atol=1e-10)


def test_of_two_chains_the_one_the_motion_leaves_is_dropped_in_the_step(arm, pose) -> None:
    q, p, _, _ = pose
    ctl = controller(arm, q, config(drift_gain=0.0, bias_ratio=1.0, bias_choice="fixed"))
    u1 = np.array([0.5, math.sqrt(0.75), 0.0])
    ests = [est(p + 0.17 * X, track=0), est(p + 0.16 * u1, track=1)]
    v = np.array([0.05, -0.01, 0.0])
    res = ctl.step(q, v, 0.0, ests, DT)
    assert res.mode == "shared" and res.active == (0,) and list(ctl._bias) == [0]
    assert res.qdot_o.shape == (10,) and res.N is None  # inspect is off by default
    # the command is shaped again for the chain kept (ball 1, the nearer, asked for no bias)
    obs = {0: (p + 0.17 * X, STILL), 1: (p + 0.16 * u1, STILL)}
    np.testing.assert_array_equal(res.twist[:3], ctl._shape(obs, p, v))
    np.testing.assert_array_equal(res.bias, res.twist[:3] - v)
    assert res.bias[2] > 0.03
    np.testing.assert_array_equal(res.force, -30.0 * v)


def _two(arm, pose, cfg, v, v_obs1=STILL):
    q, p, R, J = pose
    ctl = controller(arm, q, cfg, R_des=tilted(R))
    obs = {0: (p + cfg.threshold_m * X, STILL), 1: (p + cfg.threshold_m * Y, v_obs1)}
    attach(ctl, q, p, obs)
    twist = np.r_[v, cfg.k_ori * orientation_error(tilted(R), R)]
    return ctl, obs, twist, ctl._damping(J)


def test_free_one_drops_the_chain_whose_ball_the_motion_leaves(arm, pose) -> None:
    q, p, _, J = pose
    cfg = config(drift_gain=0.0, command_deadband=0.05)
    ctl, obs, twist, lam = _two(arm, pose, cfg, np.array([0.05, -0.05, 0.0]), 0.1 * Y)
    ch0 = ctl.chains[0]
    sol = ctl._free_one(q, J, twist, lam, obs, p, DT)
    assert sol is not None and ctl.chains == {0: ch0} and list(ctl._bias) == [0]
    again = ctl._solve(q, J, twist, lam, obs, p, DT, False)
    for a, b in zip(sol, again, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_free_one_keeps_both_chains_where_both_are_needed(arm, pose) -> None:
    q, p, _, J = pose
    ctl, obs, twist, lam = _two(arm, pose, config(drift_gain=0.0), np.array([0.05, 0.02, 0.0]))
    before = dict(ctl.chains)
    assert ctl._free_one(q, J, twist, lam, obs, p, DT) is None
    assert list(ctl.chains) == [0, 1] and all(ctl.chains[k] is before[k] for k in before)
    assert list(ctl._bias) == [0, 1]


def test_one_chain_is_kept_while_the_command_leaves_within_the_band(arm, pose) -> None:
    q, p, _, _ = pose
    ctl = controller(arm, q)
    c = p + 0.17 * Y
    assert ctl.step(q, 0.05 * Y, 0.0, [est(c)], DT).mode == "shared"
    for cos, mode in [(-0.05, "shared"), (-0.15, "free")]:
        v = 0.05 * np.array([math.sqrt(1 - cos**2), cos, 0.0])
        assert ctl.step(q, v, 0.0, [est(c)], DT).mode == mode


def test_the_solved_motion_approaching_a_ball_attaches_its_chain(arm, pose, monkeypatch):
    """Where the solved q̇ approaches a ball within d that the command leaves alone, the
    step attaches its chain and solves again."""
    q, p, _, J = pose
    sides = []

    def roomy(arm_, q_, p_, *rest):
        sides.append((q_, p_))
        return Z

    monkeypatch.setattr(shared, "roomy_direction", roomy)
    ctl = controller(arm, q, ControllerConfig(bias_ratio=5.0, activate_cos=0.9))
    seen = []

    def approached(obs, p_, v_tool):
        seen.append(v_tool)
        return [0] if len(seen) == 1 else []

    ctl._approached = approached
    v = np.array([0.04, 0.03, 0.0])  # cos 0.6 < activate_cos: no chain from the command
    res = ctl.step(q, v, 0.0, [est(p + 0.17 * Y)], DT, inspect=True)
    expect = J[:3] @ (dls_inverse(J, res.lam) @ np.r_[v, res.twist[3:]])
    np.testing.assert_allclose(seen[0], expect, rtol=0, atol=1e-15)
    assert res.mode == "shared" and res.active == (0,) and len(seen) == 1
    assert len(sides) == 1 and sides[0][0] is not None and (sides[0][1] == p).all()
    np.testing.assert_array_equal(sides[0][0], q)
    np.testing.assert_allclose(res.tips[0], p + 0.175 * Y, atol=1e-15)
    assert res.N is not None and res.N.shape == (10, 10)
    np.testing.assert_array_equal(res.bias, res.twist[:3] - v)
    assert norm3(res.bias) > 0.01  # the twist was shaped for the new chain
    assert res.force.any()


@pytest.mark.parametrize(
    ("c", "v_tool", "v_obs", "hit"),
    [
        (0.125 * X, 0.125 * X, STILL, [1]),
        (0.25 * X, 0.125 * X, STILL, [1]),  # on d
        ((0.25 + TINY) * X, 0.125 * X, STILL, []),
        (0.125 * X, 2.0**-10 * X, STILL, []),  # at the deadband
        (0.125 * X, 2.0**-9 * X, STILL, [1]),
        (0.125 * Y, [0.125, 0.09375, 0.0], STILL, []),  # cos = 0.6 = activate_cos
        (0.125 * Y, [0.09375, 0.125, 0.0], STILL, [1]),  # cos = 0.8
        (0.125 * X, STILL, -0.125 * X, [1]),  # the ball comes at the tool
        (0.125 * X, -0.125 * X, STILL, []),
        (0.5 * X, 0.125 * X, STILL, []),
        (1e-9 * X, 0.125 * X, STILL, []),
    ],
)
def test_approached_at_its_boundaries(arm, pose, c, v_tool, v_obs, hit) -> None:
    ctl = controller(arm, pose[0], EXACT)
    ctl._update_chains({0: (0.125 * Z, STILL)}, ORIGIN, 0.125 * Z, pose[0])
    assert list(ctl.chains) == [0]
    obs = {0: (0.125 * Z, STILL), 1: (np.asarray(c, float), np.asarray(v_obs, float))}
    out = ctl._approached(obs, ORIGIN, np.asarray(v_tool, dtype=float))
    assert out == hit
    assert ctl._approached({0: obs[0]}, ORIGIN, 0.125 * Z) == []  # a chained one is skipped


def test_approached_measures_from_the_tool(arm, pose) -> None:
    ctl = controller(arm, pose[0], EXACT)
    p = np.array([0.5, -0.25, 0.375])
    assert ctl._approached({2: (p + 0.125 * X, STILL)}, p, 0.125 * X) == [2]
    assert ctl._approached({2: (p + 0.125 * X, STILL)}, p, -0.125 * X) == []


# -- speed limits in shared mode ------------------------------------------------------------
def test_shared_speed_limits_keep_the_constraints_part(arm, pose) -> None:
    q, p, R, J = pose
    cfg = config()
    ctl = controller(arm, q, cfg, R_des=tilted(R))
    obs = {0: (p + 0.17 * Y, 0.01 * Z)}
    attach(ctl, q, p, obs)
    locked = np.zeros(7, bool)
    e = orientation_error(tilted(R), R)
    lam = ctl._damping(J)
    slow = np.r_[0.02, 0.0, 0.01, cfg.k_ori * e]
    qdot_o = ctl._solve(q, J, slow, lam, obs, p, DT, False)[0]
    assert speed_scale(qdot_o[:7], arm.qd_max) < 1.0
    qd, qv, s = ctl._limit_speed(qdot_o, J, slow, lam, obs, p, locked)
    assert s == 1.0
    np.testing.assert_array_equal(qd, qdot_o[:7])
    np.testing.assert_array_equal(qv, qdot_o[7:])
    fast = np.r_[0.6, 0.0, 0.36, cfg.k_ori * e]
    qdot_o = ctl._solve(q, J, fast, lam, obs, p, DT, False)[0]
    assert 1.0 < speed_scale(qdot_o[:7], arm.qd_max) < 2.0
    qd, qv, s = ctl._limit_speed(qdot_o, J, fast, lam, obs, p, locked)
    a = ctl._constraint_part(J, fast, lam, obs, p, locked)
    out, s_ref = priority_scale(a, qdot_o - a, np.r_[arm.qd_max, np.full(3, np.inf)])
    assert s == s_ref and 0.0 < s < 1.0
    np.testing.assert_array_equal(np.r_[qd, qv], out)
    assert speed_scale(qd, arm.qd_max) <= 1.0 + 1e-12
    whole, _, f = scale_to_limits(qdot_o[:7], arm.qd_max)
    assert np.abs(qd - whole).max() > 1e-6  # not the whole-scaling of free motion
    ctl.chains = {}
    qd, qv, s = ctl._limit_speed(qdot_o[:7], J, fast, lam, obs, p, locked)
    assert s == f and qv.shape == (0,)
    np.testing.assert_array_equal(qd, whole)


def test_the_constraint_part_is_the_damped_projection_of_x_c(arm, pose) -> None:
    q, p, R, J = pose
    cfg = config(drift_gain=2.5)
    ctl = controller(arm, q, cfg, R_des=tilted(R))
    obs = {0: (p + 0.16 * Y, 0.02 * X)}
    attach(ctl, q, p, obs)
    twist = np.r_[0.0, 0.03, 0.0, cfg.k_ori * orientation_error(tilted(R), R)]
    lam = 0.02
    J_c, x_c, A, _, _ = reference(ctl, J, twist, lam, obs, p)
    W_inv = np.linalg.inv(_metric(cfg, J, 1))
    a = ctl._constraint_part(J, twist, lam, obs, p, np.zeros(7, bool))
    np.testing.assert_allclose(a, W_inv @ J_c.T @ np.linalg.solve(A, x_c), atol=1e-10)


def _metric(cfg, J, k):
    m = J.shape[1]
    W = np.zeros((m + 3 * k, m + 3 * k))
    W[:m, :m] = J.T @ J + cfg.arm_metric_reg * np.eye(m)
    W[m:, m:] = cfg.virtual_weight * np.eye(3 * k)
    return W


# -- the constraint system ------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"arm_metric": "joint", "virtual_weight": 0.25},
        {"hold_orientation": False, "drift_gain": 40.0, "drift_max_speed": 0.05},
    ],
)
def test_the_constraint_system_of_two_chains(arm, pose, kw) -> None:
    q, p, _, J = pose
    cfg = config(**{"drift_gain": 2.5, **kw})
    ctl = controller(arm, q, cfg)
    obs = {0: (p + 0.16 * Y, 0.02 * X), 1: (p + np.array([0.12, 0.0, -0.1]), -0.01 * Z)}
    attach(ctl, q, p, obs)
    ctl.chains[1].theta = np.array([0.1, -0.2, 0.05])
    twist = np.r_[0.01, 0.02, 0.03, -0.04, 0.05, 0.06]
    lam = 0.03
    J_c, x_c, WJt, A, tips = ctl._constraint_system(J, twist, lam, obs, p)
    J_ref, x_ref, A_ref, _, _ = reference(ctl, J, twist, lam, obs, p)
    np.testing.assert_array_equal(J_c, J_ref)
    np.testing.assert_allclose(x_c, x_ref, rtol=1e-14, atol=1e-17)
    rows = 9 if cfg.hold_orientation else 6
    assert J_c.shape == (rows, 13) and WJt.shape == (13, rows) and A.shape == (rows, rows)
    if cfg.arm_metric == "cartesian":
        W = _metric(cfg, J, 2)
    else:
        W = np.diag(np.r_[np.ones(7), np.full(6, cfg.virtual_weight)])
    np.testing.assert_allclose(WJt, np.linalg.solve(W, J_c.T), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(A, A_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.diag(A - J_c @ WJt), 0.03**2 - cfg.lam_min**2, atol=1e-13)
    for i, ch in enumerate(ctl.chains.values()):
        np.testing.assert_allclose(tips[i], p + ch.link(), atol=1e-15)
    if "drift_max_speed" in kw:
        assert norm3(x_c[:3]) == pytest.approx(0.05, rel=1e-14)  # saturated
    else:
        assert norm3(x_c[:3]) < cfg.drift_max_speed
    _, _, _, A0, _ = ctl._constraint_system(J, twist, 0.0, obs, p)
    np.testing.assert_array_equal(A0, J_c @ WJt)  # λ < λ_min: no damping


# -- locks, damping and the fallbacks -------------------------------------------------------
def test_free_and_locked_solves(arm, pose) -> None:
    q, _, _, J = pose
    ctl = controller(arm, q)
    twist = np.r_[0.01, 0.02, -0.03, 0.01, 0.0, -0.02]
    none = np.zeros(7, bool)
    np.testing.assert_array_equal(ctl._solve_free(J, twist, 0.3, none), dls_inverse(J, 0.3) @ twist)
    Jl, lam = ctl._locked_jacobian(J, 0.3, none)
    assert Jl is J and lam == 0.3
    lock = np.zeros(7, bool)
    lock[[1, 4]] = True
    Jz = J.copy()
    Jz[:, [1, 4]] = 0.0
    lam_z = ctl._damping(Jz)
    qd = ctl._solve_free(J, twist, 0.3, lock)
    np.testing.assert_array_equal(qd, dls_inverse(Jz, lam_z) @ twist)
    assert qd[1] == 0.0 and qd[4] == 0.0
    Jl, lam = ctl._locked_jacobian(J, 0.3, lock)
    np.testing.assert_array_equal(Jl, Jz)
    assert lam == lam_z and J[:, 1].any() and J[:, 4].any()  # J itself is left alone


def test_the_damping_follows_the_manipulability(arm, pose) -> None:
    q, _, _, J = pose
    cfg = config(lam_min=0.002, lam_max=0.07, manipulability_w0=0.5)
    ctl = controller(arm, q, cfg)
    w = manipulability(J)
    assert w < 0.5
    assert ctl._damping(J) == adaptive_damping(w, 0.5, 0.07, 0.002)
    assert ctl._damping(J) != adaptive_damping(w, 0.5, 0.07)
    assert controller(arm, q, config(lam_min=0.002))._damping(J) == 0.002


def test_the_range_locks_accumulate_until_no_new_joint_locks(arm, pose, monkeypatch) -> None:
    q, p, _, J = pose
    rounds = [[2], [5], []]
    judged = []

    def scripted(q_, qdot, dt, q_min, q_max, margin):
        judged.append(qdot.copy())
        out = np.zeros(7, bool)
        out[rounds[min(len(judged), 3) - 1]] = True
        return out

    monkeypatch.setattr(shared, "joints_to_lock", scripted)
    ctl = controller(arm, q)
    res = ctl.step(q, [0.02, 0.01, 0.0], 0.0, [est(p + 0.17 * Y)], DT)
    assert res.mode == "shared" and len(judged) == 3
    assert res.locked.tolist() == [i in (2, 5) for i in range(7)]
    assert res.qdot[2] == 0.0 and res.qdot[5] == 0.0 and res.qdot.any()
    assert judged[1][2] == 0.0 and judged[1][5] != 0.0
    judged.clear()
    free = controller(arm, q).step(q, [0.02, 0.01, 0.0], 0.0, [], DT)
    assert free.locked.tolist() == [i in (2, 5) for i in range(7)]
    lock = free.locked
    np.testing.assert_array_equal(free.qdot, ctl._solve_free(J, free.twist, free.lam, lock))


@pytest.mark.parametrize("where", ["solve", "part"])
def test_a_singular_constraint_is_regularised_by_1e_8(arm, pose, monkeypatch, where) -> None:
    q, p, R, J = pose
    real = shared.spd_solve
    seen = []

    def once_singular(A, B):  # the constraint's A (6, 6) is singular the first time
        if A.shape == (6, 6):
            seen.append(A.copy())
            if len(seen) == 1:
                raise np.linalg.LinAlgError("singular")
        return real(A, B)

    ctl = controller(arm, q, R_des=tilted(R))
    obs = {0: (p + 0.17 * Y, STILL)}
    attach(ctl, q, p, obs)
    twist = np.r_[0.01, 0.02, 0.0, 0.0, 0.01, 0.0]
    lam = ctl._damping(J)
    none = np.zeros(7, bool)
    if where == "solve":
        expect = ctl._solve_shared(J, twist, lam, obs, p, none, False)[0]
    else:
        expect = ctl._constraint_part(J, twist, lam, obs, p, none)
    monkeypatch.setattr(shared, "spd_solve", once_singular)
    if where == "solve":
        got = ctl._solve_shared(J, twist, lam, obs, p, none, False)[0]
    else:
        got = ctl._constraint_part(J, twist, lam, obs, p, none)
    A1, A2 = seen[-2], seen[-1]
    np.testing.assert_array_equal(np.diag(A2), np.diag(A1) + 1e-8)
    np.testing.assert_array_equal(A2 - np.diag(np.diag(A2)), A1 - np.diag(np.diag(A1)))
    np.testing.assert_allclose(got, expect, atol=1e-6)


# -- stale estimates ------------------------------------------------------------------------
@pytest.mark.parametrize("policy", ["hold", "stop"])
def test_stale_estimates_follow_the_policy_at_the_boundary(arm, pose, policy) -> None:
    q, p, _, _ = pose
    cfg = config(stale_policy=policy, stale_after_s=0.25)
    for t, stale in [(0.25, False), (0.25 + TINY, True)]:
        ctl = controller(arm, q, cfg)
        res = ctl.step(q, 0.05 * Y, t, [est(p + 0.17 * Y, stamp=0.0)], DT)
        assert res.stale is stale
        if stale and policy == "stop":
            assert res.mode == "stopped" and res.scale == 0.0 and res.active == (0,)
            assert res.locked.dtype == bool and res.locked.shape == (7,) and not res.locked.any()
            assert not res.qdot.any()  # the command goes at the ball: ignored
            np.testing.assert_array_equal(res.force, -30.0 * 0.05 * Y)
        else:
            assert res.mode == "shared" and res.scale == 1.0 and res.qdot.any()


def test_stopped_the_arm_follows_only_a_command_that_backs_away(arm, pose) -> None:
    q, p, R, J = pose
    cfg = config(stale_policy="stop")
    c = p + 0.17 * Y
    still = controller(arm, q, cfg, R_des=tilted(R)).step(q, STILL, 1.0, [est(c)], DT)
    assert still.mode == "stopped" and not still.qdot.any()  # no command: the hold waits too
    v = np.array([-0.1, -0.05, 0.0])  # backs away from c (v·(p − c) > 0, v·(p + c) < 0)
    assert v @ (p - c) > 0 > v @ (p + c)
    ctl = controller(arm, q, cfg, R_des=tilted(R))
    res = ctl.step(q, v, 1.0, [est(c)], DT)
    assert res.mode == "stopped" and res.stale and res.active == ()
    np.testing.assert_array_equal(res.qdot, dls_inverse(J, res.lam) @ res.twist)
    fast = controller(arm, q, config(stale_policy="stop", k_lin=10.0, command_max_speed=5.0))
    res = fast.step(q, 20 * v, 1.0, [est(c)], DT)
    raw = dls_inverse(J, res.lam) @ res.twist
    np.testing.assert_array_equal(res.qdot, raw * (1.0 / speed_scale(raw, arm.qd_max)))
    assert res.scale == 0.0


def test_stopped_the_arm_backs_away_with_its_range_locks(arm, pose, monkeypatch) -> None:
    q, p, _, J = pose
    lock = np.zeros(7, bool)
    lock[3] = True
    monkeypatch.setattr(shared, "joints_to_lock", lambda *a: lock.copy())
    ctl = controller(arm, q, config(stale_policy="stop"))
    res = ctl.step(q, [-0.1, -0.05, 0.0], 1.0, [est(p + 0.17 * Y)], DT)
    assert res.mode == "stopped" and res.qdot[3] == 0.0
    np.testing.assert_array_equal(res.qdot, ctl._solve_free(J, res.twist, res.lam, lock))


# -- whole-arm protection -------------------------------------------------------------------
@pytest.mark.parametrize(
    ("policy", "c", "vel", "t", "mode"),
    [
        ("stop", (0.41, -0.25, 0.62), (0.0, -0.3, 0.0), 0.3, "stopped"),
        ("hold", (0.14359114, -0.11786317, 0.8866827), (0.0, 0.0, -0.5), 0.0, "free"),
    ],
)
def test_the_protection_moves_the_arm_from_a_ball_coming_at_it(arm, pose, policy, c, vel, t, mode):
    q, _, R, _ = pose
    cfg = ControllerConfig(stale_policy=policy, k_lin=2.0)
    ctl = controller(arm, q, cfg, R_des=R)
    res = ctl.step(q, [0.0, 0.01, 0.0], t, [est(np.array(c), 0.0, np.array(vel))], DT)
    assert res.mode == mode and res.protected is True
    assert np.abs(res.qdot).max() > 0.5  # the nominal command is (nearly) still
    assert res.clearance_m < 0.05 and res.closest is not None and norm3(res.v_lost) > 0.1
    F = -cfg.whole_arm.block_gain * res.v_lost / 2.0
    np.testing.assert_allclose(res.force, F * min(1.0, 12.0 / norm3(F)), rtol=1e-14)
    assert norm3(res.force) <= 12.0 + 1e-12


def test_the_block_force_and_the_filter_fields(arm, pose) -> None:
    ctl = controller(arm, pose[0], config(k_lin=2.0))
    force = np.array([1.0, 0.5, 0.0])
    fr = FilterResult(np.zeros(7), True, False, 0.01, (1, 0), np.array([0.125, 0.0, 0.0]))
    np.testing.assert_array_equal(ctl._with_block(force, fr), [-0.875, 0.5, 0.0])
    big = FilterResult(np.zeros(7), True, True, -0.01, (2, 1), np.array([1.0, 0.0, 0.0]))
    F = ctl._with_block(force, big)
    np.testing.assert_allclose(F, np.array([-14.0, 0.5, 0.0]) * (12.0 / math.hypot(14.0, 0.5)))
    slack = FilterResult(np.zeros(7), False, False, 0.01, (1, 0), np.array([0.125, 0.0, 0.0]))
    assert ctl._with_block(force, slack) is force
    assert ctl._with_block(force, None) is force
    assert SharedController._filter_fields(None) == {}
    fields = SharedController._filter_fields(big)
    assert list(fields) == ["protected", "relaxed", "clearance_m", "closest", "v_lost"]
    assert fields["protected"] is True and fields["relaxed"] is True
    assert fields["clearance_m"] == -0.01 and fields["closest"] == (2, 1)
    assert fields["v_lost"] is big.v_lost


# -- three chains, exact zero rates, the speed limit at 1, a fast shared step -------------
def _three(arm, pose, cfg):
    q, p, _, _ = pose
    ctl = controller(arm, q, cfg)
    obs = {0: (p + 0.17 * X, STILL), 1: (p + 0.17 * Y, STILL), 2: (p - 0.17 * Z, STILL)}
    return ctl, obs


def test_three_chains_fill_their_own_columns_and_integrate_their_own_joints(arm, pose):
    q, p, _, J = pose
    ctl, obs = _three(arm, pose, config(drift_gain=0.0))
    ctl._free_one = lambda *a: None  # keep all three
    ests = [est(c, track=k) for k, (c, _) in obs.items()]
    res = ctl.step(q, [0.05, 0.02, -0.03], 0.0, ests, DT)
    assert res.active == (0, 1, 2) and res.qdot_o.shape == (16,) and res.J_c.shape == (12, 16)
    for i in range(3):
        np.testing.assert_array_equal(res.thetas[i], res.qdot_o[7 + 3 * i : 10 + 3 * i] * DT)
    for ch in ctl.chains.values():
        ch.theta = np.zeros(3)
    J_ref = reference(ctl, J, res.twist, res.lam, obs, p)[0]
    np.testing.assert_allclose(res.J_c, J_ref, atol=1e-15)


def test_free_one_needs_a_rate_above_the_deadband(arm, pose) -> None:
    """No motion at all (zero twist, still balls, no drift): the rate is exactly 0, which
    a deadband of 0 does not exceed."""
    q, p, _, J = pose
    ctl, obs, _, lam = _two(arm, pose, config(drift_gain=0.0, command_deadband=0.0), STILL)
    assert ctl._free_one(q, J, np.zeros(6), lam, obs, p, DT) is None
    assert list(ctl.chains) == [0, 1] and list(ctl._bias) == [0, 1]


def test_a_shared_command_exactly_at_the_limit_is_left_alone(arm, pose) -> None:
    q, p, R, J = pose
    ctl = controller(arm, q, config(), R_des=tilted(R))
    obs = {0: (p + 0.17 * Y, 0.01 * Z)}
    attach(ctl, q, p, obs)
    twist = np.r_[0.02, 0.0, 0.01, ctl.cfg.k_ori * orientation_error(tilted(R), R)]
    qdot_o = ctl._solve(q, J, twist, ctl._damping(J), obs, p, DT, False)[0]
    qdot_o[0] = arm.qd_max[0]  # one joint exactly at its limit, the others within theirs
    assert speed_scale(qdot_o[:7], arm.qd_max) == 1.0
    qd, qv, s = ctl._limit_speed(qdot_o, J, twist, ctl._damping(J), obs, p, np.zeros(7, bool))
    assert s == 1.0
    np.testing.assert_array_equal(qd, qdot_o[:7])
    np.testing.assert_array_equal(qv, qdot_o[7:])


def test_a_fast_shared_step_slows_only_the_operators_part(arm, pose) -> None:
    q, p, R, J = pose
    cfg = config(k_lin=6.0, command_max_speed=5.0)
    ctl = controller(arm, q, cfg, R_des=tilted(R))
    v = np.array([0.1, 0.05, 0.02])
    res = ctl.step(q, v, 0.0, [est(p + 0.17 * Y)], DT)
    assert res.mode == "shared" and 0.0 < res.scale < 1.0
    assert speed_scale(res.qdot, arm.qd_max) == pytest.approx(1.0, abs=1e-12)
    twin = controller(arm, q, cfg, R_des=tilted(R))
    obs = {0: (p + 0.17 * Y, STILL)}
    attach(twin, q, p, obs)
    lam, none = twin._damping(J), np.zeros(7, bool)
    qdot_o = twin._solve(q, J, res.twist, lam, obs, p, DT, False)[0]
    a = twin._constraint_part(J, res.twist, lam, obs, p, none)
    out, s = priority_scale(a, qdot_o - a, np.r_[arm.qd_max, np.full(3, np.inf)])
    assert res.scale == s
    np.testing.assert_array_equal(res.qdot, out[:7])
    np.testing.assert_array_equal(res.qdot_o[7:], out[7:])
