"""Eq. (5) in closed loop without pybullet: the null-space step, the distance d, the held
orientation, the speed limits, the weighting (plain vs weighted), the head-on deadlock,
hysteresis, several and moving obstacles, stale estimates."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from vlink.controller.config import ControllerConfig, FeedbackConfig
from vlink.controller.kinematics import ArmModel
from vlink.controller.perception import ObstacleEstimate
from vlink.controller.shared import SharedController

ARM = ArmModel()
R_DOWN = np.diag([-1.0, 1.0, -1.0])
START = np.array([0.41, -0.41, 0.45])
GOAL = np.array([0.56, 0.15, 0.45])
DT = 1.0 / 500
D = 0.175


@dataclass
class Log:
    p: list = field(default_factory=list)
    mode: list = field(default_factory=list)
    dist: list = field(default_factory=list)  # (n_obstacles,) tool-centre distances
    ori: list = field(default_factory=list)
    speed_ratio: list = field(default_factory=list)
    tip_rate: list = field(default_factory=list)
    results: list = field(default_factory=list)

    @property
    def active(self) -> np.ndarray:
        return np.array([m == "shared" for m in self.mode])


def lateral() -> np.ndarray:
    line = (GOAL - START) / np.linalg.norm(GOAL - START)
    return np.cross([0.0, 0.0, 1.0], line)


def drive(
    cfg: ControllerConfig,
    obstacles: list[tuple[np.ndarray, np.ndarray]],
    T: float = 8.0,
    speed: float = 0.15,
    command=None,
    stamp=None,
    keep: bool = False,
    inspect: bool = False,
) -> Log:
    """Tool from START towards GOAL (or ``command(t, p)``); obstacles (centre, velocity)."""
    q = ARM.solve_ik(START, R_DOWN)
    ctl = SharedController(ARM, cfg)
    ctl.reset(q, R_DOWN)
    log = Log()
    for k in range(round(T / DT)):
        t = k * DT
        p, _ = ARM.tool_pose(q)
        if command is None:
            e = GOAL - p
            n = np.linalg.norm(e)
            v = e / n * min(speed, 1.5 * n) if n > 1e-6 else np.zeros(3)
        else:
            v = command(t, p)
        centres = [c + vel * t for c, vel in obstacles]
        ests = [
            ObstacleEstimate(c, 0.06, t if stamp is None else stamp(t), velocity=vel, track_id=i)
            for i, (c, (_, vel)) in enumerate(zip(centres, obstacles, strict=True))
        ]
        res = ctl.step(q, np.r_[v, 0, 0, 0], t, ests, DT, inspect=inspect)
        if res.J_c is not None:
            log.tip_rate.append(np.linalg.norm(res.J_c[: 3 * len(res.active)] @ res.qdot_o))
        q = q + res.qdot * DT
        log.p.append(res.p_tool)
        log.mode.append(res.mode)
        log.dist.append([np.linalg.norm(res.p_tool - c) for c in centres])
        log.ori.append(np.degrees(res.ori_err_rad))
        log.speed_ratio.append(np.max(np.abs(res.qdot) / ARM.qd_max))
        if keep:
            log.results.append(res)
        assert ARM.within_limits(q, tol=1e-9)
    p, _ = ARM.tool_pose(q)
    log.p.append(p)
    return log


def test_null_space_step_leaves_the_virtual_tip_still() -> None:
    cfg = ControllerConfig(drift_gain=0.0)
    log = drive(cfg, [(0.5 * (START + GOAL) + 0.03 * lateral(), np.zeros(3))], T=5.0, keep=True,
                inspect=True)  # fmt: skip
    assert log.active.sum() > 500
    assert max(log.tip_rate) < 1e-9
    res = next(r for r in log.results if r.mode == "shared")
    n = res.N.shape[0]
    assert res.J_c.shape == (6, n) and n == 10
    np.testing.assert_allclose(res.J_c @ res.N, 0.0, atol=1e-9)
    np.testing.assert_allclose(res.N @ res.N, res.N, atol=1e-9)


def test_long_run_keeps_d_holds_orientation_and_speed_limits() -> None:
    c = 0.5 * (START + GOAL) + 0.03 * lateral()
    log = drive(ControllerConfig(), [(c, np.zeros(3))], T=12.0)
    dist = np.array(log.dist)[:, 0]
    active = log.active
    assert active.sum() * DT > 1.0  # over a second of avoidance
    assert np.max(np.abs(dist[active] - D)) < 0.002  # d ± 2 mm while active
    assert dist.min() > D - 0.002
    assert max(log.ori) < 2.0  # degrees, the whole run
    assert max(log.speed_ratio) <= 1.0 + 1e-12
    assert np.linalg.norm(log.p[-1] - GOAL) < 0.02


def test_speed_limits_scale_the_command_as_a_whole() -> None:
    cfg = ControllerConfig(k_lin=6.0, command_max_speed=5.0)  # 0.9 m/s at the tool: too fast
    c = 0.5 * (START + GOAL) + 0.03 * lateral()
    log = drive(cfg, [(c, np.zeros(3))], T=2.0, keep=True)
    scales = [r.scale for r in log.results]
    assert min(scales) < 0.99  # the limit was hit ...
    assert max(log.speed_ratio) <= 1.0 + 1e-12  # ... and never exceeded
    dist = np.array(log.dist)[:, 0]
    assert dist.min() > D - 0.003


@pytest.mark.parametrize("weighted", [True, False])
def test_weighted_projection_slides_plain_one_sticks(weighted: bool) -> None:
    """docs/design.md's prototype: 15 cm/s, 3 cm off the centre, 12 s (plain: 0.45 m short)."""
    if weighted:
        cfg = ControllerConfig()
    else:
        cfg = ControllerConfig(virtual_weight=1.0, arm_metric="joint", bias_ratio=0.0)
    c = 0.5 * (START + GOAL) + 0.03 * lateral()
    log = drive(cfg, [(c, np.zeros(3))], T=12.0)
    miss = np.linalg.norm(log.p[-1] - GOAL)
    if weighted:
        assert miss < 0.05 and max(log.ori) < 1.2
    else:
        assert miss > 0.3


def test_head_on_deadlock_and_its_bias() -> None:
    c = 0.5 * (START + GOAL)  # exactly on the line: the command points at the centre
    stuck = drive(ControllerConfig(bias_ratio=0.0), [(c, np.zeros(3))], T=8.0)
    assert np.linalg.norm(stuck.p[-1] - GOAL) > 0.25
    freed = drive(ControllerConfig(), [(c, np.zeros(3))], T=8.0)
    assert np.linalg.norm(freed.p[-1] - GOAL) < 0.02
    z = np.array(freed.p)[:, 2]
    assert z.max() > START[2] + 0.1  # went over the ball (bias_direction up)
    assert np.array(freed.dist).min() > D - 0.002


def test_activation_hysteresis() -> None:
    c = START + np.array([0.0, 0.17, 0.0])  # inside d at the start

    def command(t: float, p: np.ndarray) -> np.ndarray:
        if t < 0.5:
            return np.array([0, 0.05, 0])  # towards: activates, pushed out to d
        if t < 0.7:
            return np.array([0.05, 0, 0])  # tangential, 1 cm (cos > -release_cos): stays
        return np.array([0, -0.05, 0])  # away: released

    log = drive(ControllerConfig(), [(c, np.zeros(3))], T=1.0, command=command)
    modes = np.array(log.mode)
    i1, i2 = round(0.5 / DT), round(0.7 / DT)
    assert (modes[1:i2] == "shared").all()
    assert (modes[i2 + 1 :] == "free").all()
    assert abs(np.array(log.dist)[i1, 0] - D) < 0.002
    # hysteresis band: a command at cos = -0.05 keeps the chain, one at cos = -0.15 drops it
    ctl = SharedController(ARM, ControllerConfig())
    q = ARM.solve_ik(START, R_DOWN)
    ctl.reset(q, R_DOWN)
    est = [ObstacleEstimate(START + np.array([0.0, 0.17, 0.0]), 0.06, 0.0)]
    assert ctl.step(q, [0, 0.05, 0], 0.0, est, DT).mode == "shared"
    for cos, mode in [(-0.05, "shared"), (-0.15, "free")]:
        v = 0.05 * np.array([np.sqrt(1 - cos**2), cos, 0.0])
        assert ctl.step(q, v, 0.0, est, DT).mode == mode


def test_two_obstacles_get_two_chains() -> None:
    mid = 0.5 * (START + GOAL)
    obs = [(mid + 0.10 * lateral(), np.zeros(3)), (mid - 0.10 * lateral(), np.zeros(3))]
    log = drive(ControllerConfig(), obs, T=10.0, keep=True)
    assert max(len(r.active) for r in log.results) == 2
    dist = np.array(log.dist)
    assert dist.min() > D - 0.003
    assert max(log.ori) < 2.0


def test_moving_obstacle_is_tracked_by_the_tip() -> None:
    mid = 0.5 * (START + GOAL)
    vel = -0.04 * lateral()  # drifts across the path at 4 cm/s
    log = drive(ControllerConfig(), [(mid + 0.25 * lateral(), vel)], T=10.0)
    dist = np.array(log.dist)[:, 0]
    assert log.active.any()
    assert dist.min() > D - 0.003
    assert np.max(np.abs(dist[log.active] - D)) < 0.003


def test_moving_obstacle_onto_a_still_tool_pushes_it_away() -> None:
    vel = np.array([0.0, -0.05, 0.0])
    log = drive(ControllerConfig(), [(START + np.array([0.0, 0.30, 0.0]), vel)], T=4.0,
                command=lambda t, p: np.zeros(3))  # fmt: skip
    dist = np.array(log.dist)[:, 0]
    assert log.active.any()
    assert dist.min() > D - 0.003


@pytest.mark.parametrize("policy", ["hold", "stop"])
def test_stale_estimates_follow_the_policy(policy: str) -> None:
    c = 0.5 * (START + GOAL) + 0.03 * lateral()
    cfg = ControllerConfig(stale_policy=policy, stale_after_s=0.2)
    # the estimate freezes at t = 1 s (perception lost): stamp stays 1.0
    log = drive(cfg, [(c, np.zeros(3))], T=4.0, stamp=lambda t: min(t, 1.0))
    modes = np.array(log.mode)
    late = modes[round(2.5 / DT) :]
    if policy == "stop":
        assert "stopped" in late
        p = np.array(log.p)
        stopped = np.where(modes == "stopped")[0]
        assert np.linalg.norm(p[stopped[-1]] - p[stopped[0]]) < 1e-9
    else:
        assert "stopped" not in modes
        assert np.array(log.dist)[:, 0].min() > D - 0.002


def test_stacking_the_orientation_removes_the_drift() -> None:
    """Tip-only projection (joint metric) lets the null-space motion turn the tool; stacking
    the orientation rows holds it (the cartesian metric alone keeps it small too)."""
    c = 0.5 * (START + GOAL) + 0.03 * lateral()
    joint = {"arm_metric": "joint", "bias_ratio": 0.0}
    tip_only = drive(ControllerConfig(hold_orientation=False, **joint), [(c, np.zeros(3))], T=6.0)
    stacked = drive(ControllerConfig(**joint), [(c, np.zeros(3))], T=6.0)
    assert max(tip_only.ori) > 2.0
    assert max(stacked.ori) < 0.05


def _weighted_metric(cfg: ControllerConfig, J: np.ndarray, k: int) -> np.ndarray:
    """W of the module docstring: diag(JᵀJ + μI, w_v I_3k) for the cartesian arm metric."""
    m = J.shape[1]
    W = np.zeros((m + 3 * k, m + 3 * k))
    W[:m, :m] = J.T @ J + cfg.arm_metric_reg * np.eye(m)
    W[m:, m:] = cfg.virtual_weight * np.eye(3 * k)
    return W


def test_the_step_solves_eq5_with_the_jacobian_of_the_true_tip() -> None:
    """The J_c that ``step`` builds is the finite-difference Jacobian of p_tool(q) + r(θ) and
    of the tool's rotation; q̇_o = N q̇_d + J_c^# ẋ_c with N the W-weighted projector."""
    import pinocchio as pin

    from vlink.controller.dls import dls_inverse

    cfg = ControllerConfig(drift_gain=0.0)
    q = ARM.solve_ik([0.45, -0.3, 0.45], R_DOWN)
    p, _, J = ARM.kinematics(q)
    est = [ObstacleEstimate(p + np.array([0.0, 0.17, 0.0]), 0.06, 0.0)]
    ctl = SharedController(ARM, cfg)
    ctl.reset(q, R_DOWN)
    assert ctl.step(q, [0.0, 0.05, 0.0], 0.0, est, DT).mode == "shared"
    chain = next(iter(ctl.chains.values()))
    chain.theta = np.array([0.2, -0.3, 0.25])  # away from the anchor, below re-anchoring
    res = ctl.step(q, [0.03, 0.05, 0.01], 0.0, est, DT, inspect=True)
    theta = chain.theta - res.qdot_o[7:] * DT  # the θ the step solved at
    x0 = np.r_[q, theta]  # (q, θ): the 10 coordinates J_c is the derivative in

    def pose(x):  # the virtual tip (3,) and the tool's rotation (3, 3)
        p_tool, R_tool = ARM.tool_pose(x[:7])
        return p_tool + chain.link(x[7:]), R_tool

    J_fd, eps = np.zeros((6, 10)), 1e-6
    for i, e in enumerate(np.eye(10) * eps):
        (tip_p, R_p), (tip_m, R_m) = pose(x0 + e), pose(x0 - e)
        J_fd[:3, i] = (tip_p - tip_m) / (2 * eps)
        J_fd[3:, i] = pin.log3(R_p @ R_m.T) / (2 * eps)  # 0 for θ: the tool does not turn
    np.testing.assert_allclose(res.J_c, J_fd, atol=1e-7)
    W, N, J_c = _weighted_metric(cfg, J, 1), res.N, res.J_c
    np.testing.assert_allclose(W @ N, (W @ N).T, atol=1e-9)  # W-orthogonal, not just any
    np.testing.assert_allclose(J_c @ N, 0.0, atol=1e-9)
    W_inv = np.linalg.inv(W)
    J_sharp = W_inv @ J_c.T @ np.linalg.inv(J_c @ W_inv @ J_c.T)
    qdot_d = np.zeros(10)
    qdot_d[:7] = cfg.m_gain * dls_inverse(J, res.lam) @ res.twist
    x_c = np.r_[np.zeros(3), res.twist[3:]]  # a still obstacle, no drift: the tip stays
    np.testing.assert_allclose(res.qdot_o, res.scale * (N @ qdot_d + J_sharp @ x_c), atol=1e-9)


def test_the_damper_opposes_the_master_only_while_avoiding() -> None:
    """Eq. (6) as the step renders it: F = -K_m ẋ_M in shared mode (F·ẋ_M < 0), 0 in free."""
    damping = (20.0, 30.0, 40.0)
    q = ARM.solve_ik(START, R_DOWN)
    ctl = SharedController(ARM, ControllerConfig(), FeedbackConfig(damping=damping))
    ctl.reset(q, R_DOWN)
    c = 0.5 * (START + GOAL) + 0.03 * lateral()
    modes = set()
    for k in range(round(4.0 / DT)):
        p, _ = ARM.tool_pose(q)
        v = 0.15 * (GOAL - p) / np.linalg.norm(GOAL - p)
        res = ctl.step(q, v, k * DT, [ObstacleEstimate(c, 0.06, k * DT)], DT)
        modes.add(res.mode)
        if res.mode == "shared":
            np.testing.assert_allclose(res.force, -np.asarray(damping) * v, atol=1e-12)
            assert res.force @ v < 0
        else:
            assert not res.force.any()
        q = q + res.qdot * DT
    assert modes == {"free", "shared"}


def test_the_damper_acts_on_the_master_s_velocity_not_on_the_clipped_command() -> None:
    """The arm's command is clipped to command_max_speed (0.5 m/s); what the operator feels,
    -K_m ẋ_M, is of the hand's own 0.8 m/s (it had been of 0.5 m/s: 2.5 N, not 4 N)."""
    q = ARM.solve_ik(START, R_DOWN)
    ctl = SharedController(ARM, ControllerConfig(), FeedbackConfig(damping=(5.0, 5.0, 5.0)))
    ctl.reset(q, R_DOWN)
    u = (GOAL - START) / np.linalg.norm(GOAL - START)
    res = ctl.step(q, 0.8 * u, 0.0, [ObstacleEstimate(START + 0.17 * u, 0.06, 0.0)], DT)
    assert res.mode == "shared" and res.command_status == "clipped"
    np.testing.assert_allclose(res.force, -5.0 * 0.8 * u, atol=1e-12)
    bad = ctl.step(q, [np.nan, 0, 0], 0.0, [ObstacleEstimate(START + 0.17 * u, 0.06, 0.0)], DT)
    assert bad.command_status == "rejected" and not bad.force.any()


def test_joints_stopped_at_their_range_keep_the_tip_constraint(monkeypatch) -> None:
    """Joints that would enter their limit band are locked and the law solved again until no
    new joint locks: the locked joints stand still and J_o q̇_o = ẋ_v (0 here) still holds,
    also where three solves in a row each lock another joint."""
    import vlink.controller.shared as shared

    solves: list[np.ndarray] = []
    real = shared.joints_to_lock

    def counted(*args):  # the real function, counting the solves it judges
        solves.append(real(*args))
        return solves[-1]

    monkeypatch.setattr(shared, "joints_to_lock", counted)
    rng = np.random.default_rng(0)
    margin = np.deg2rad(ControllerConfig().joint_limit_margin_deg)
    n_locked, most_solves, n_damped, n_protected = 0, 0, 0, 0
    for _ in range(400):
        q = rng.uniform(0.6 * ARM.q_min, 0.6 * ARM.q_max)
        near = rng.choice(7, size=rng.integers(3, 6), replace=False)
        sign = rng.choice([-1.0, 1.0], size=near.size)
        q[near] = sign * (ARM.q_max[near] - rng.uniform(0.0, 3 * margin, near.size))
        p, _ = ARM.tool_pose(q)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        ctl = SharedController(ARM, ControllerConfig(drift_gain=0.0))
        ctl.reset(q)
        v = 0.3 * u + 0.1 * rng.normal(size=3)
        solves.clear()
        res = ctl.step(q, v, 0.0, [ObstacleEstimate(p + 0.1749 * u, 0.06, 0.0)], DT)
        if res.mode != "shared" or not res.locked.any():
            continue
        if res.protected:  # a link is near the ball too: the whole-arm filter's tests judge it
            n_protected += 1
            continue
        n_locked += 1
        most_solves = max(most_solves, len(solves))
        assert not res.qdot[res.locked].any()
        tip, ori = res.J_c[:3] @ res.qdot_o, res.J_c[3:] @ res.qdot_o - res.scale * res.twist[3:]
        Jl = res.J.copy()
        Jl[:, res.locked] = 0.0
        if ctl._damping(Jl) <= ctl.cfg.lam_min:  # the locked arm is regular: exact
            assert np.linalg.norm(tip) < 1e-9
            np.testing.assert_allclose(ori, 0.0, atol=1e-9)
        else:  # near singular, J_o* is damped (eq. 2): the tip creeps, < 5 % of the command
            n_damped += 1
            assert np.linalg.norm(tip) < 0.05 * np.linalg.norm(v)
        q_next = q + res.qdot * DT
        assert not real(q, res.qdot, DT, ARM.q_min, ARM.q_max, margin).any()
        assert ARM.within_limits(q_next, tol=1e-9)
    assert n_locked > 100 and most_solves >= 4  # three lock rounds, then the clean solve
    assert n_damped > 20 and n_locked - n_damped > 20  # both cases seen (115 and 72 of 187)
    assert n_protected < n_locked  # most of the poses have only the tool near the ball


@pytest.mark.parametrize("elbow", [1e-2, 1e-3, 1e-4])
def test_near_a_singularity_the_shared_step_moves_on(elbow) -> None:
    """The elbow almost straight and the drift asking along the direction the arm cannot move
    (the obstacle 4 mm inside d, there): the undamped projection asked for 20-2000 rad/s,
    which the speed limits scaled to a crawl, and at 1e-4 rad froze the arm (every joint
    locked). J_o* damped as in eq. (2) keeps the tool moving."""
    q = np.array([0.0, 0.6, 0.0, -elbow, 0.0, 1.0, 0.0])
    p, _, J = ARM.kinematics(q)
    lost = np.linalg.svd(J)[0][:3, -1]
    lost /= np.linalg.norm(lost)
    ctl = SharedController(ARM, ControllerConfig())
    ctl.reset(q)
    v = np.array([0.0, 0.1, 0.0]) + 0.1 * lost
    res = ctl.step(q, v, 0.0, [ObstacleEstimate(p + 0.171 * lost, 0.05, 0.0)], DT)
    assert res.mode == "shared" and not res.locked.any()
    assert np.linalg.norm(J[:3] @ res.qdot) > 0.01  # m/s, of a 0.14 m/s command


def test_a_joint_held_at_its_range_does_not_take_the_tool_inside_d() -> None:
    """Head-on at a ball from d, near the edge of reach: the bias takes the tool over the
    ball and the chain is released when the command points away (cos < -0.1); wrist A6 is
    then held at its range, and eq. (1) without it moved the tool in at 48 mm/s against an
    outward command, to 3.1 cm inside d. The step now checks the motion it solved, not
    only the command, and holds the tool at d where that motion approaches the ball."""
    d = ControllerConfig().threshold_m
    q = ARM.solve_ik(np.array([0.45, -0.2, 0.45]), R_DOWN)
    p0, _ = ARM.tool_pose(q)
    c = p0 + np.array([d, 0.0, 0.0])
    ctl = SharedController(ARM, ControllerConfig())
    ctl.reset(q, R_DOWN)
    closest, locked_a6 = np.inf, 0
    for k in range(round(6.0 / DT)):
        res = ctl.step(q, [0.15, 0.0, 0.0], k * DT, [ObstacleEstimate(c, 0.05, 0.0)], DT)
        locked_a6 += bool(res.locked[5])
        q = np.clip(q + res.qdot * DT, ARM.q_min, ARM.q_max)
        closest = min(closest, float(np.linalg.norm(c - ARM.tool_pose(q)[0])))
    assert locked_a6 > 100  # the case arose
    assert closest > d - 1e-3, closest
