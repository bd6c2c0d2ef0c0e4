"""Eq. (5): the shared controller, its activation state machine, weighting and drift.

Free motion is eq. (1), q̇ = J* K ẋ_M (:mod:`vlink.controller.dls`). When the tool comes
within d (``threshold_m``) of an obstacle centre and the operator's command has a component
towards it (cos > ``activate_cos``), a :class:`VirtualChain` is attached whose tip sits on
the obstacle centre; the augmented robot has m + 3k joints for k active chains. Each
control step then solves, with q̇_d = M J* K ẋ_M, M = m_gain [I_m; 0_{3k x m}]:

    q̇_o = q̇_d + W⁻¹ J_cᵀ (J_c W⁻¹ J_cᵀ)⁻¹ (ẋ_c − J_c q̇_d)
        = (I − J_c^# J_c) q̇_d + J_c^# ẋ_c,       J_c^# = W⁻¹ J_cᵀ (J_c W⁻¹ J_cᵀ)⁻¹

which is eq. (2) with ΔH = q̇_d (eq. 4) and eq. (5) when ẋ_c = 0. The constrained task
stacks, per chain, the tip's position (rows of J_o, target ẋ_v = k (p_obs − p_tip) + v_obs,
the drift correction) and, once, the tool's orientation (rows [J_ω, 0], target the
orientation-hold ω of eq. 1). Orientation is part of the *projected* task, not of q̇_d
only: the plain projection of the tip constraint alone lets the null-space motion turn
the tool (the prototype drifted 14 deg); stacking holds it (the tests bound it by 2 deg).

Weighting: W = diag(W_arm, w_v·I_3k), ``virtual_weight`` w_v. The projection is the
W-orthogonal one, i.e. the step closest to q̇_d in the norm ‖·‖_W that satisfies the
constraint. W_arm = I_m with w_v = 1 is the plain (I − J_o⁺ J_o); sliding the tool round
the sphere needs the virtual joints to turn ~1/d rad per metre, so with w_v = 1 the
projection mostly cancels the motion. A small w_v makes the virtual joints cheap.
``arm_metric: cartesian`` (default) also sets W_arm = JᵀJ + μI (μ = ``arm_metric_reg``):
a joint step then costs what it moves the tool, so the projection removes exactly the
radial part of the tool's commanded velocity and keeps its tangential part, instead of
the Cartesian distortion a joint-space metric gives (which let the tool sink under the
ball in head-on approaches). ``arm_metric: joint`` keeps W_arm = I_m.

Deactivation (hysteresis): the chain is dropped when the command points away from the
obstacle, cos < −``release_cos``, or when the tool is more than ``release_margin_m``
beyond d (the estimate jumped away). The state between −release_cos and activate_cos
keeps whatever mode it was in.

Head-on deadlock (beyond the paper): when the command pushes in with a small tangential
part, |v_t| < β v_r (β = ``bias_ratio``, v_r = inward speed), a tangential bias
b = (β v_r − |v_t|) t̂ is added, t̂ latched per activation: the direction of the
command's own tangential part if it is over β/4 of v_r, else ``bias_direction`` (default
up, over the ball) projected on the tangent plane (also when the under-passing guard
below blocks the latched direction). Heading straight at the centre the tool then
slides at β v_r; a goal inside the sphere gives a stable rest point beside it.

Under-passing guard (beyond the paper): the virtual link protects the tool point only,
and the arm hangs above a down-pointing tool, so sliding *under* a ball would bring the
tool's body and the wrist into it. While a chain is active and the tool sits lower than
``min_elevation_deg`` below the obstacle centre's horizontal plane, the command's
tangential component that would take it lower still is removed (the tool goes round the
side or over instead). ``min_elevation_deg: -90`` switches the guard off.

Bad input: a non-finite command is replaced by zero (status ``rejected``); one faster
than ``command_max_speed`` is scaled down to it (``clipped``). Non-finite estimates are
ignored. Stale estimates follow ``stale_policy`` (:mod:`vlink.controller.perception`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from vlink.controller.config import ControllerConfig, FeedbackConfig
from vlink.controller.dls import adaptive_damping, dls_inverse, manipulability, orientation_error
from vlink.controller.feedback import damper_force
from vlink.controller.kinematics import ArmModel
from vlink.controller.limits import joints_to_lock, scale_to_limits
from vlink.controller.perception import ObstacleEstimate
from vlink.controller.virtual_chain import VirtualChain, augmented_jacobian

F64 = NDArray[np.float64]


@dataclass
class StepResult:
    """What one control step decided, and the objects it built (for tests and plots).

    ``qdot`` (m,) is the arm command [rad/s]; ``qdot_o`` (m+3k,) the augmented one while
    shared; ``J`` (6, m) the tool Jacobian; ``J_c`` the stacked constraint Jacobian and
    ``N`` (m+3k, m+3k) the weighted projector (``inspect=True`` only); ``active`` the keys
    of the active chains; ``force`` (3,) the master force [N]; ``scale`` the speed-limit
    factor; ``locked`` (m,) joints held at a range limit.
    """

    qdot: F64
    mode: str
    p_tool: F64
    R_tool: F64
    J: F64
    twist: F64
    force: F64
    lam: float
    scale: float
    locked: NDArray[np.bool_]
    command_status: str
    stale: bool
    active: tuple[int, ...] = ()
    qdot_o: F64 | None = None
    J_c: F64 | None = None
    N: F64 | None = None
    thetas: tuple[F64, ...] = ()
    tips: tuple[F64, ...] = ()
    bias: F64 = field(default_factory=lambda: np.zeros(3))
    ori_err_rad: float = 0.0


class _Chain(VirtualChain):
    """A virtual chain plus the activation's latched bias direction."""

    bias_dir: F64 | None = None


class SharedController:
    """The shared controller of eq. (5) for one arm.

    Args:
        arm: kinematic model with limits.
        cfg: controller config (threshold, gains, weighting, hysteresis, limits).
        feedback: damper config of eq. (6) (default: 30 N·s/m, 12 N).
        avoidance: False runs eq. (1) only (the paper's condition without the algorithm).
    """

    def __init__(
        self,
        arm: ArmModel,
        cfg: ControllerConfig | None = None,
        feedback: FeedbackConfig | None = None,
        avoidance: bool = True,
    ) -> None:
        self.arm, self.cfg = arm, cfg or ControllerConfig()
        self.fb = feedback or FeedbackConfig()
        self.avoidance = avoidance
        self._bias_default = np.asarray(self.cfg.bias_direction, dtype=np.float64)
        self._bias_default /= np.linalg.norm(self._bias_default)
        self._margin = np.deg2rad(self.cfg.joint_limit_margin_deg)
        self.R_des: F64 = np.eye(3)
        self.chains: dict[int, _Chain] = {}

    def reset(self, q: ArrayLike, R_des: ArrayLike | None = None) -> None:
        """Start a session at ``q``: hold ``R_des`` (default: the tool's current orientation)."""
        _, R = self.arm.tool_pose(q)
        self.R_des = R if R_des is None else np.asarray(R_des, dtype=np.float64)
        self.chains = {}

    # -- inputs ---------------------------------------------------------------------------
    def _command(self, xdot_master: ArrayLike) -> tuple[F64, str]:
        x = np.asarray(xdot_master, dtype=np.float64)
        if x.shape not in ((3,), (6,)):
            raise ValueError(f"master command must have shape (3,) or (6,), got {x.shape}")
        v = x[:3]
        if not np.all(np.isfinite(x)):
            return np.zeros(3), "rejected"
        n = float(np.linalg.norm(v))
        if n > self.cfg.command_max_speed:
            return v * (self.cfg.command_max_speed / n), "clipped"
        return v.copy(), "ok"

    def _obstacles(
        self, obstacles: list[ObstacleEstimate], t: float, p_tool: F64
    ) -> tuple[dict[int, tuple[F64, F64]], bool]:
        """key -> (p_obs (3,), v_obs (3,)), and whether a near obstacle is stale."""
        out: dict[int, tuple[F64, F64]] = {}
        stale_near = False
        for i, est in enumerate(obstacles):
            c = np.asarray(est.center_world, dtype=np.float64)
            vel = np.asarray(est.velocity, dtype=np.float64)
            if c.shape != (3,) or not np.all(np.isfinite(c)):
                continue
            if vel.shape != (3,) or not np.all(np.isfinite(vel)):
                vel = np.zeros(3)
            key = est.track_id if est.track_id is not None else i
            age = t - est.stamp_s
            if age <= self.cfg.stale_after_s:
                out[key] = (c + vel * max(age, 0.0), vel)
            else:
                out[key] = (c, np.zeros(3))
                if np.linalg.norm(c - p_tool) < 2.0 * self.cfg.threshold_m:
                    stale_near = True
        return out, stale_near

    # -- the state machine ----------------------------------------------------------------
    def _update_chains(self, obs: dict[int, tuple[F64, F64]], p: F64, v: F64) -> None:
        cfg, d = self.cfg, self.cfg.threshold_m
        speed = float(np.linalg.norm(v))
        moving = speed > cfg.command_deadband
        for key in [k for k in self.chains if k not in obs]:
            del self.chains[key]
        for key, (p_obs, _) in obs.items():
            delta = p_obs - p
            dist = float(np.linalg.norm(delta))
            cos = float(v @ delta) / (speed * dist) if moving and dist > 1e-9 else 0.0
            if key in self.chains:
                if (moving and cos < -cfg.release_cos) or dist > d + cfg.release_margin_m:
                    del self.chains[key]
            elif dist <= d and moving and cos > cfg.activate_cos:
                self.chains[key] = _Chain(p, p_obs, d, cfg.reanchor_rad)

    def _guard_elevation(self, obs: dict[int, tuple[F64, F64]], p: F64, v: F64) -> F64:
        """Remove the tangential part of ``v`` that takes the tool further under a ball."""
        limit = np.sin(np.deg2rad(self.cfg.min_elevation_deg))
        if limit <= -1.0 + 1e-9:
            return v
        for key in self.chains:
            rel = p - obs[key][0]  # obstacle centre -> tool
            n = float(np.linalg.norm(rel))
            if n < 1e-9 or rel[2] / n > limit:
                continue
            e = rel / n
            down = np.array([0.0, 0.0, -1.0]) - (-e[2]) * e  # tangential "lower" direction
            nd = float(np.linalg.norm(down))
            if nd < 1e-9:
                continue
            down /= nd
            s = float(v @ down)
            if s > 0:
                v = v - s * down
        return v

    def _bias(self, obs: dict[int, tuple[F64, F64]], p: F64, v: F64) -> F64:
        """Tangential bias against the head-on deadlock (module docstring)."""
        beta = self.cfg.bias_ratio
        if beta <= 0 or not self.chains:
            return np.zeros(3)
        key = min(self.chains, key=lambda k: np.linalg.norm(obs[k][0] - p))
        u = obs[key][0] - p
        u /= max(np.linalg.norm(u), 1e-12)
        v_r = float(v @ u)
        v_t = v - v_r * u
        nt = float(np.linalg.norm(v_t))
        if v_r <= 0 or nt >= beta * v_r:
            return np.zeros(3)
        ch = self.chains[key]
        if ch.bias_dir is None:
            ch.bias_dir = v_t / nt if nt > 0.25 * beta * v_r else self._bias_default.copy()
        t_dir = ch.bias_dir - (ch.bias_dir @ u) * u
        if np.linalg.norm(t_dir) < 1e-6:  # latched direction along u: any normal will do
            t_dir = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        t_dir /= np.linalg.norm(t_dir)
        return (beta * v_r - nt) * t_dir

    # -- the step -------------------------------------------------------------------------
    def step(
        self,
        q: ArrayLike,
        xdot_master: ArrayLike,
        t: float,
        obstacles: list[ObstacleEstimate],
        dt: float,
        inspect: bool = False,
    ) -> StepResult:
        """One control step: returns the arm's q̇ (the caller integrates q ← q + q̇ dt).

        Args:
            q: (m,) joint angles [rad].
            xdot_master: (6,) master twist (or (3,) linear velocity) [m/s, rad/s]; only the
                linear part is the operator's (the orientation is held).
            t: sim time [s] (ages the estimates).
            obstacles: the perception's current estimates.
            dt: control period [s]; the virtual joints are integrated with it.
            inspect: also build the projector N.
        """
        q = np.asarray(q, dtype=np.float64)
        m = self.arm.nq
        if q.shape != (m,):
            raise ValueError(f"q must have shape ({m},), got {q.shape}")
        cfg = self.cfg
        v_master, status = self._command(xdot_master)
        p, R, J = self.arm.kinematics(q)
        lam = self._damping(J)
        obs, stale_near = self._obstacles(obstacles, t, p) if self.avoidance else ({}, False)
        v = cfg.k_lin * v_master
        if self.avoidance:
            self._update_chains(obs, p, v)
        bias = np.zeros(3)
        if self.chains:
            v = self._guard_elevation(obs, p, v)
            bias = self._bias(obs, p, v)
            if np.any(bias):
                guarded = self._guard_elevation(obs, p, v + bias)
                if np.linalg.norm(guarded - v - bias) > 0.5 * np.linalg.norm(bias):
                    for ch in self.chains.values():  # bias blocked by the guard: go up
                        ch.bias_dir = self._bias_default.copy()
                bias = guarded - v
        e_ori = orientation_error(self.R_des, R)
        twist = np.concatenate([v + bias, cfg.k_ori * e_ori])
        force = (
            damper_force(v_master, self.fb.damping, self.fb.f_max) if self.chains else np.zeros(3)
        )
        base = dict(
            p_tool=p,
            R_tool=R,
            J=J,
            twist=twist,
            force=force,
            lam=lam,
            bias=bias,
            command_status=status,
            ori_err_rad=float(np.linalg.norm(e_ori)),
        )
        if stale_near and cfg.stale_policy == "stop":
            return StepResult(
                qdot=np.zeros(m),
                mode="stopped",
                scale=0.0,
                stale=True,
                locked=np.zeros(m, bool),
                active=tuple(self.chains),
                **base,
            )
        locked = np.zeros(m, dtype=bool)
        for _ in range(3):  # lock joints that would leave their range, then solve again
            if self.chains:
                qdot_o, J_c, N = self._solve_shared(J, twist, lam, obs, p, locked, inspect)
            else:
                qdot_o, J_c, N = self._solve_free(J, twist, lam, locked), None, None
            new = joints_to_lock(q, qdot_o[:m], dt, self.arm.q_min, self.arm.q_max, self._margin)
            if not np.any(new & ~locked):
                break
            locked |= new
        qdot, qv, scale = scale_to_limits(qdot_o[:m], self.arm.qd_max, qdot_o[m:])
        qdot[locked] = 0.0
        for i, ch in enumerate(self.chains.values()):
            ch.integrate(qv[3 * i : 3 * i + 3], dt)
        shared = bool(self.chains)
        return StepResult(
            qdot=qdot, mode="shared" if shared else "free", scale=scale, stale=stale_near,
            locked=locked, active=tuple(self.chains),
            qdot_o=np.concatenate([qdot, qv]) if shared else None, J_c=J_c, N=N,
            thetas=tuple(c.theta.copy() for c in self.chains.values()),
            tips=tuple(c.tip(p) for c in self.chains.values()), **base,
        )  # fmt: skip

    def _damping(self, J: F64) -> float:
        """λ of eq. (1) from the manipulability of ``J`` (module :mod:`dls`)."""
        c = self.cfg
        return adaptive_damping(manipulability(J), c.manipulability_w0, c.lam_max, c.lam_min)

    def _solve_free(self, J: F64, twist: F64, lam: float, locked: NDArray[np.bool_]) -> F64:
        """Eq. (1) with locked joints' columns removed."""
        if not np.any(locked):
            return dls_inverse(J, lam) @ twist
        Jl = J.copy()
        Jl[:, locked] = 0.0
        return dls_inverse(Jl, self._damping(Jl)) @ twist

    def _solve_shared(
        self,
        J: F64,
        twist: F64,
        lam: float,
        obs: dict[int, tuple[F64, F64]],
        p: F64,
        locked: NDArray[np.bool_],
        inspect: bool,
    ) -> tuple[F64, F64, F64 | None]:
        """Eq. (5) with the weighted, stacked projection (module docstring)."""
        cfg, m, k = self.cfg, self.arm.nq, len(self.chains)
        Jl = J
        if np.any(locked):
            Jl = J.copy()
            Jl[:, locked] = 0.0
            lam = self._damping(Jl)
        qdot_d = np.zeros(m + 3 * k)
        qdot_d[:m] = cfg.m_gain * (dls_inverse(Jl, lam) @ twist)  # M J* K ẋ_M
        chains = list(self.chains.values())
        J_o = augmented_jacobian(Jl[:3], chains)
        x_v = np.empty(3 * k)
        for i, (key, ch) in enumerate(self.chains.items()):
            p_obs, v_obs = obs[key]
            xv = cfg.drift_gain * (p_obs - ch.tip(p)) + v_obs  # eq. (2), ẋ_v ≠ 0
            n = float(np.linalg.norm(xv))
            x_v[3 * i : 3 * i + 3] = (
                xv if n <= cfg.drift_max_speed else xv * (cfg.drift_max_speed / n)
            )
        if cfg.hold_orientation:
            J_w = np.zeros((3, m + 3 * k))
            J_w[:, :m] = Jl[3:]
            J_c, x_c = np.vstack([J_o, J_w]), np.concatenate([x_v, twist[3:]])
        else:
            J_c, x_c = J_o, x_v
        WJt = np.empty((m + 3 * k, J_c.shape[0]))  # W⁻¹ J_cᵀ, (m+3k, rows)
        if cfg.arm_metric == "cartesian":  # W_arm = JᵀJ + μI: W⁻¹ Jᵀ = Jᵀ (JJᵀ + μI)⁻¹ form
            W_arm = Jl.T @ Jl + cfg.arm_metric_reg * np.eye(m)
            WJt[:m] = np.linalg.solve(W_arm, J_c[:, :m].T)
        else:
            WJt[:m] = J_c[:, :m].T
        WJt[m:] = J_c[:, m:].T / cfg.virtual_weight
        A = J_c @ WJt
        try:
            y = np.linalg.solve(A, x_c - J_c @ qdot_d)
        except np.linalg.LinAlgError:  # constraint rank lost (arm singular): damp slightly
            A = A + 1e-8 * np.eye(A.shape[0])
            y = np.linalg.solve(A, x_c - J_c @ qdot_d)
        qdot_o = qdot_d + WJt @ y
        N = np.eye(m + 3 * k) - WJt @ np.linalg.solve(A, J_c) if inspect else None
        return qdot_o, J_c, N
