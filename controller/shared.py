"""Eq. (5): the shared controller, its activation state machine, weighting and drift.

Free motion is eq. (1), q̇ = J* K ẋ_M (:mod:`vlink.controller.dls`). When the tool comes
within d (``threshold_m``) of an obstacle centre and the operator's command has a component
towards it (cos > ``activate_cos``, relative to the obstacle's velocity), a
:class:`VirtualChain` is attached whose tip sits on the obstacle centre; the augmented
robot has m + 3k joints for k active chains. Each control step then solves, with
q̇_d = M J* K ẋ_M, M = m_gain [I_m; 0_{3k x m}]:

    q̇_o = q̇_d + W⁻¹ J_cᵀ (J_c W⁻¹ J_cᵀ + λ_c² I)⁻¹ (ẋ_c − J_c q̇_d)
        = (I − J_c^# J_c) q̇_d + J_c^# ẋ_c,       J_c^# = W⁻¹ J_cᵀ (J_c W⁻¹ J_cᵀ + λ_c² I)⁻¹

which is eq. (2) with ΔH = q̇_d (eq. 4) and eq. (5) when ẋ_c = 0. J_c^# is damped as the
paper's J_o* is, by the singular part of eq. (1)'s schedule, λ_c² = λ² − λ_min²: zero where
the arm (its locked joints' columns removed) is regular, so that the constraint then holds
exactly, and up to λ_max² near a singularity, where the undamped projection asked for
hundreds of rad/s when the drift correction pointed along the direction the arm cannot move
(the speed limits then scaled the whole step to a crawl, or locked every joint). Damped, the
tip creeps by λ_c² (J_c W⁻¹ J_cᵀ + λ_c² I)⁻¹ (ẋ_c − J_c q̇_d), which the drift term corrects.

The constrained task stacks, per chain, the tip's position (rows of J_o, target ẋ_v = k
(p_obs − p_tip) + v_obs, the drift correction) and, once, the tool's orientation (rows [J_ω,
0], target the orientation-hold ω of eq. 1). Orientation is part of the *projected* task,
not of q̇_d only: projecting the tip constraint alone lets the null-space motion turn the
tool (docs/design.md's prototype drifted 14 deg; here 3.4 deg with a joint-space metric);
stacking holds it to 0.001 deg (``hold_orientation``).

Weighting: W = diag(W_arm, w_v·I_3k), ``virtual_weight`` w_v. The projection is the
W-orthogonal one, i.e. the step closest to q̇_d in the norm ‖·‖_W that satisfies the
constraint. W_arm = I_m with w_v = 1 is the plain (I − J_o⁺ J_o); sliding the tool round
the sphere needs the virtual joints to turn ~1/d rad per metre, so with w_v = 1 the
projection mostly cancels the motion. A small w_v makes the virtual joints cheap.
``arm_metric: cartesian`` (default) also sets W_arm = JᵀJ + μI (μ = ``arm_metric_reg``):
a joint step then costs what it moves the tool, so the projection removes the radial part
of the tool's commanded velocity and keeps its tangential part (shrunk by about
1/(1 + w_v/d²), 3 % at the defaults, as the virtual joints still cost w_v), instead of
the Cartesian distortion a joint-space metric gives (which let the tool sink under the
ball in head-on approaches). ``arm_metric: joint`` keeps W_arm = I_m.

Deactivation (hysteresis): the chain is dropped when the command points away from the
obstacle, cos < −``release_cos``, or when the tool is more than ``release_margin_m``
beyond d (the estimate jumped away). The state between −release_cos and activate_cos
keeps whatever mode it was in. Both tests read the command; after the solve, an obstacle
within d without a chain that the solved motion J_v q̇ approaches (a joint held at its range
makes eq. (1) move the tool elsewhere than commanded) gets its chain for the step after all.

Beyond the paper, the command is shaped while a chain is active
(:mod:`vlink.controller.shaping`): an under-passing guard (``min_elevation_deg``) and a
deterministic tangential bias against the head-on deadlock (``bias_ratio``,
``bias_direction``). Several obstacles give several chains (their tip rows are stacked);
a moving obstacle's velocity enters ẋ_v.

Bad input: a non-finite command is replaced by zero (status ``rejected``); one faster
than ``command_max_speed`` is scaled down to it (``clipped``). What the controller believes
of the estimates (aged, extrapolated, inflated; a non-finite one replaced by the last good
one of its track) is :mod:`vlink.controller.beliefs`; stale ones follow ``stale_policy``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlink.controller.beliefs import ObstacleBook, Obstacles
from vlink.controller.bias_side import roomy_direction
from vlink.controller.clearance import Balls
from vlink.controller.config import ControllerConfig, FeedbackConfig
from vlink.controller.dls import (
    adaptive_damping,
    dls_inverse,
    manipulability,
    orientation_error,
    spd_solve,
)
from vlink.controller.feedback import damper_force
from vlink.controller.kinematics import ArmModel
from vlink.controller.limits import joints_to_lock, priority_scale, scale_to_limits, speed_scale
from vlink.controller.perception import ObstacleEstimate
from vlink.controller.shaping import guard_elevation, norm3, sanitize_command, tangential_bias
from vlink.controller.virtual_chain import VirtualChain
from vlink.controller.whole_arm import FilterResult, WholeArmFilter
from vlink.errors import InputError

F64 = NDArray[np.float64]


@dataclass
class StepResult:
    """What one control step decided, and the objects it built (for tests and plots).

    ``qdot`` (m,) is the arm command [rad/s]; ``mode`` "free" (eq. 1), "shared" (eq. 5),
    "stopped" (stale estimate, ``stale_policy: stop``) or "waiting" (no report from the
    perception yet); ``qdot_o`` (m+3k,) the augmented
    command while shared; ``J`` (6, m) the tool Jacobian; ``J_c`` the stacked constraint
    Jacobian (3k+3, m+3k) and ``N`` (m+3k, m+3k) the weighted projector (``inspect=True``
    only); ``active`` the keys of the active chains; ``thetas``/``tips`` their virtual
    joint states [rad] and tips [m]; ``force`` (3,) the master force [N]; ``scale`` the
    speed-limit factor; ``locked`` (m,) joints held at a range limit. Whole-arm protection
    (:mod:`vlink.controller.whole_arm`): ``protected`` it changed the command this step,
    ``relaxed`` no motion met every damper, ``clearance_m`` the least capsule-ball
    clearance, ``closest`` its (capsule, ball) indices, ``v_lost`` (3,) the tool velocity
    it took away [m/s].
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
    protected: bool = False
    relaxed: bool = False
    clearance_m: float = math.inf
    closest: tuple[int, int] | None = None
    v_lost: F64 = field(default_factory=lambda: np.zeros(3))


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
        b = np.asarray(self.cfg.bias_direction, dtype=np.float64)
        self._bias_dir = b / norm3(b)
        self._min_elev = math.radians(self.cfg.min_elevation_deg)
        self._margin = math.radians(self.cfg.joint_limit_margin_deg)
        self._damping_fb = np.asarray(self.fb.damping, dtype=np.float64)
        self.R_des: F64 = np.eye(3)
        self.chains: dict[int, VirtualChain] = {}
        self._bias: dict[int, F64] = {}
        self.book = ObstacleBook(self.cfg)
        self._stale: list[F64] = []
        wa = self.cfg.whole_arm
        self.protect = WholeArmFilter(arm, wa, self._margin) if avoidance and wa.enabled else None
        self._balls = Balls.empty()

    def reset(self, q: ArrayLike, R_des: ArrayLike | None = None) -> None:
        """Start a session at ``q``: hold ``R_des`` (default: the tool's current orientation)."""
        _, R = self.arm.tool_pose(q)
        self.R_des = R if R_des is None else np.asarray(R_des, dtype=np.float64)
        self.chains = {}
        self._bias = {}
        self.book.reset()

    # -- inputs ---------------------------------------------------------------------------
    def _attach(self, key: int, q: F64, p: F64, obs: Obstacles) -> None:
        """A chain for obstacle ``key`` at the tool ``p``, and its side for the bias."""
        cfg = self.cfg
        self.chains[key] = VirtualChain(p, obs[key][0], cfg.threshold_m, cfg.reanchor_rad)
        if cfg.bias_choice == "roomy" and self.protect is not None and cfg.bias_ratio > 0:
            centers = {k: c for k, (c, _) in obs.items()}
            self._bias[key] = roomy_direction(
                self.arm, q, p, key, centers, self._balls, cfg.threshold_m, self._bias_dir,
                self._min_elev, self._margin,
            )  # fmt: skip
        else:
            self._bias[key] = self._bias_dir

    def _update_chains(self, obs: Obstacles, p: F64, v: F64, q: F64) -> None:
        """Activation and deactivation with hysteresis (module docstring).

        The direction test uses the command relative to the obstacle, v − v_obs, so an
        obstacle moving onto a still tool activates the chain too.
        """
        cfg, d = self.cfg, self.cfg.threshold_m
        for key in [k for k in self.chains if k not in obs]:
            self._drop(key)  # not in the perception's list: not there
        for key, (p_obs, v_obs) in obs.items():
            v_rel = v - v_obs
            speed = norm3(v_rel)
            moving = speed > cfg.command_deadband
            delta = p_obs - p
            dist = norm3(delta)
            cos = float(v_rel @ delta) / (speed * dist) if moving and dist > 1e-9 else 0.0
            if key in self.chains:
                if (moving and cos < -cfg.release_cos) or dist > d + cfg.release_margin_m:
                    self._drop(key)
            elif dist <= d and moving and cos > cfg.activate_cos:
                self._attach(key, q, p, obs)

    def _drop(self, key: int) -> None:
        del self.chains[key]
        self._bias.pop(key, None)

    def _shape(self, obs: Obstacles, p: F64, v: F64) -> F64:
        """Guard and bias relative to the active obstacles; returns the shaped velocity."""
        for key in self.chains:
            v = guard_elevation(v, p, obs[key][0], self._min_elev)
        key = min(self.chains, key=lambda k: norm3(obs[k][0] - p))
        bias = tangential_bias(v, p, obs[key][0], self.cfg.bias_ratio, self._bias[key])
        if bias.any():
            w = v + bias
            for k in self.chains:
                w = guard_elevation(w, p, obs[k][0], self._min_elev)
            return w
        return v

    # -- the step -------------------------------------------------------------------------
    def step(
        self,
        q: ArrayLike,
        xdot_master: ArrayLike,
        t: float,
        obstacles: list[ObstacleEstimate],
        dt: float,
        inspect: bool = False,
        perceiving: bool = True,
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
            perceiving: False while the perception has not reported yet (mode
                ``waiting``: the arm holds still with the avoidance on).

        Raises:
            ValueError: ``q`` or ``xdot_master`` has the wrong shape.
        """
        q = np.asarray(q, dtype=np.float64)
        x = np.asarray(xdot_master, dtype=np.float64)
        m, cfg = self.arm.nq, self.cfg
        if q.shape != (m,) or not np.isfinite(q).all():
            raise InputError(f"q must be {m} finite joint angles, got {q!r}")
        if x.shape not in ((3,), (6,)):
            raise InputError(f"master command must have shape (3,) or (6,), got {x.shape}")
        v_master, status = sanitize_command(x, cfg.command_max_speed)
        if self.protect is not None:
            p, R, J, oMi, J_joints = self.arm.joint_kinematics(q)
        else:
            p, R, J = self.arm.kinematics(q)
        lam = self._damping(J)
        if self.avoidance:
            seen = self.book.believe(obstacles, t, p)
            obs, stale_near, self._balls, self._stale = (
                seen.obs,
                seen.stale_near,
                seen.balls,
                seen.stale,
            )
        else:
            obs, stale_near = {}, False
        v = cfg.k_lin * v_master
        if self.avoidance:
            self._update_chains(obs, p, v, q)
        e_ori = orientation_error(self.R_des, R)
        # eq. (6) on the master's own velocity: the clip bounds the arm's command, not what the
        # operator feels; a rejected (non-finite) command gives none
        v_hand = x[:3] if status != "rejected" else v_master
        twist, force = self._command(obs, p, v, e_ori, v_hand)
        base = dict(
            p_tool=p,
            R_tool=R,
            J=J,
            twist=twist,
            lam=lam,
            bias=twist[:3] - v,
            command_status=status,
            ori_err_rad=norm3(e_ori),
        )
        if not perceiving and self.avoidance:
            # no report from the perception yet: nothing is known of the world, so the arm
            # holds still (an empty list later means free space; this one means no news)
            return StepResult(qdot=np.zeros(m), mode="waiting", scale=0.0, stale=False,
                              locked=np.zeros(m, bool), force=np.zeros(3), **base)  # fmt: skip
        if stale_near and cfg.stale_policy == "stop":
            # the operator's command is ignored unless it backs away from every stale ball
            # near the tool; the protection still moves the arm out of the way of a ball
            # that comes at it
            nominal = np.zeros(m)
            if all(float(v @ (p - c)) > 0.0 for c in self._stale):
                nominal = self._solve_free(J, twist, lam, np.zeros(m, bool))
                lock = joints_to_lock(q, nominal, dt, self.arm.q_min, self.arm.q_max, self._margin)
                if lock.any():
                    nominal = self._solve_free(J, twist, lam, lock)
                    nominal[lock] = 0.0
                nominal, _, _ = scale_to_limits(nominal, self.arm.qd_max)
            fr = self._protect(q, nominal, J, oMi, J_joints, dt) if self.protect else None
            return StepResult(
                qdot=fr.qdot if fr else nominal,
                mode="stopped",
                scale=0.0,
                stale=True,
                locked=np.zeros(m, bool),
                active=tuple(self.chains),
                force=self._with_block(force, fr),
                **self._filter_fields(fr),
                **base,
            )
        qdot_o, J_c, N, tips, locked = self._solve(q, J, twist, lam, obs, p, dt, inspect)
        if self.avoidance and (guard := self._approached(obs, p, J[:3] @ qdot_o[:m])):
            # the arm's own motion (a joint held at its range, the damped law near a
            # singularity) would take the tool in towards an obstacle within d that the
            # command leaves alone: the chain holds it at d for this step after all
            for key in guard:
                self._attach(key, q, p, obs)
            twist, force = self._command(obs, p, v, e_ori, v_hand)
            base.update(twist=twist, bias=twist[:3] - v)
            qdot_o, J_c, N, tips, locked = self._solve(q, J, twist, lam, obs, p, dt, inspect)
        if len(self.chains) > 1 and (freed := self._free_one(q, J, twist, lam, obs, p, dt)):
            qdot_o, J_c, N, tips, locked = freed
            twist, force = self._command(obs, p, v, e_ori, v_hand)
            base.update(twist=twist, bias=twist[:3] - v)
        qdot, qv, scale = self._limit_speed(qdot_o, J, twist, lam, obs, p, locked)
        fr = self._protect(q, qdot, J, oMi, J_joints, dt) if self.protect else None
        if fr is not None:
            qdot = fr.qdot
        for i, ch in enumerate(self.chains.values()):
            ch.integrate(qv[3 * i : 3 * i + 3], dt)
        shared = bool(self.chains)
        return StepResult(
            qdot=qdot,
            mode="shared" if shared else "free",
            scale=scale,
            stale=stale_near,
            locked=locked,
            qdot_o=np.concatenate([qdot, qv]) if shared else None,
            J_c=J_c,
            N=N,
            thetas=tuple(c.theta.copy() for c in self.chains.values()),
            tips=tips,
            active=tuple(self.chains),
            force=self._with_block(force, fr),
            **self._filter_fields(fr),
            **base,
        )

    # -- whole-arm protection and speed limits ---------------------------------------------
    def _protect(self, q: F64, qdot: F64, J: F64, oMi: list, J_joints: list, dt: float):
        assert self.protect is not None
        return self.protect(q, qdot, J, oMi, J_joints, self._balls, dt)

    @staticmethod
    def _filter_fields(fr: FilterResult | None) -> dict:
        if fr is None:
            return {}
        return dict(protected=fr.binding, relaxed=fr.relaxed, clearance_m=fr.min_clearance_m,
                    closest=fr.closest, v_lost=fr.v_lost)  # fmt: skip

    def _with_block(self, force: F64, fr: FilterResult | None) -> F64:
        """The master force plus, where the protection held the tool back, a damper against
        the blocked direction, −K_b v_lost / k_lin, saturated with it to ``f_max``."""
        if fr is None or not fr.binding:
            return force
        F = force - self.cfg.whole_arm.block_gain * fr.v_lost / self.cfg.k_lin
        n = norm3(F)
        return F * (self.fb.f_max / n) if n > self.fb.f_max else F

    def _limit_speed(
        self, qdot_o: F64, J: F64, twist: F64, lam: float, obs: Obstacles, p: F64,
        locked: NDArray[np.bool_],
    ) -> tuple[F64, F64, float]:  # fmt: skip
        """``(q̇ (m,), θ̇ (3k,), factor)`` within the joint speed limits.

        Free motion is scaled as a whole (its direction kept). In shared mode the
        constraint's own part a = J_c^# ẋ_c (the tip following the obstacle, the drift
        correction, the orientation hold) keeps priority: q̇ = a + s (q̇_o − a) with the
        largest s ≤ 1 that the limits allow (:func:`vlink.controller.limits.priority_scale`),
        so that only the operator's part is slowed; ``factor`` is s.
        """
        m = self.arm.nq
        if not self.chains or speed_scale(qdot_o[:m], self.arm.qd_max) <= 1.0:
            qdot, qv, scale = scale_to_limits(qdot_o[:m], self.arm.qd_max, qdot_o[m:])
            return qdot, qv, scale
        a = self._constraint_part(J, twist, lam, obs, p, locked)
        out, s = priority_scale(a, qdot_o - a, np.concatenate(
            [self.arm.qd_max, np.full(len(qdot_o) - m, np.inf)]))  # fmt: skip
        return out[:m], out[m:], s

    def _free_one(self, q: F64, J: F64, twist: F64, lam: float, obs: Obstacles, p: F64, dt: float):
        """With several chains active, the first whose ball the motion solved without its
        chain leaves (ḋ > 0 relative to the ball): that chain is dropped and the solve
        without it returned; None where every chain is needed.

        Two chains hold the tool on the circle where their spheres meet; where the operator
        heads along that circle's axis (two balls in a row), neither chain's command test
        ever releases, and the tool stalls. The chain that only pulls the tool in is the one
        to let go."""
        every = dict(self.chains)
        for key in every:
            self.chains = {k: c for k, c in every.items() if k != key}
            sol = self._solve(q, J, twist, lam, obs, p, dt, False)
            p_obs, v_obs = obs[key]
            rel = p - p_obs
            rate = float((J[:3] @ sol[0][: self.arm.nq] - v_obs) @ rel) / max(norm3(rel), 1e-9)
            if rate > self.cfg.command_deadband:
                self._bias.pop(key, None)
                return sol
        self.chains = every
        return None

    def _command(self, obs: Obstacles, p: F64, v: F64, e_ori: F64, v_hand: F64) -> tuple[F64, F64]:
        """The twist K ẋ_M (6,), shaped while a chain is active, and the master force (3,)."""
        twist = np.empty(6)
        twist[:3] = self._shape(obs, p, v) if self.chains else v
        twist[3:] = self.cfg.k_ori * e_ori
        if not self.chains:
            return twist, np.zeros(3)
        return twist, damper_force(v_hand, self._damping_fb, self.fb.f_max)

    def _solve(
        self,
        q: F64,
        J: F64,
        twist: F64,
        lam: float,
        obs: Obstacles,
        p: F64,
        dt: float,
        inspect: bool,
    ) -> tuple[F64, F64 | None, F64 | None, tuple[F64, ...], NDArray[np.bool_]]:
        """Eq. (5) while a chain is active, else eq. (1), with range locks: the joints that
        would leave their range are locked and the law solved again, until a solve locks no
        new joint. Each pass adds one at least, so there are at most m + 1, and the last solve
        holds the constraint with every locked column removed (its q̇ there is 0).

        Returns ``(q̇_o (m+3k,), J_c, N, tips, locked (m,))``."""
        m = self.arm.nq
        locked = np.zeros(m, dtype=bool)
        while True:
            if self.chains:
                qdot_o, J_c, N, tips = self._solve_shared(J, twist, lam, obs, p, locked, inspect)
            else:
                qdot_o, J_c, N, tips = self._solve_free(J, twist, lam, locked), None, None, ()
            new = joints_to_lock(q, qdot_o[:m], dt, self.arm.q_min, self.arm.q_max, self._margin)
            if not (new & ~locked).any():
                return qdot_o, J_c, N, tips, locked
            locked |= new

    def _approached(self, obs: Obstacles, p: F64, v_tool: F64) -> list[int]:
        """The obstacles without a chain within d that the tool's velocity ``v_tool`` (that
        of the solved q̇, relative to theirs) approaches (cos > ``activate_cos``)."""
        cfg, out = self.cfg, []
        for key, (p_obs, v_obs) in obs.items():
            if key in self.chains:
                continue
            v_rel, delta = v_tool - v_obs, p_obs - p
            speed, dist = norm3(v_rel), norm3(delta)
            if dist <= cfg.threshold_m and speed > cfg.command_deadband and dist > 1e-9:
                if float(v_rel @ delta) / (speed * dist) > cfg.activate_cos:
                    out.append(key)
        return out

    # -- the two laws ---------------------------------------------------------------------
    def _damping(self, J: F64) -> float:
        """λ of eq. (1) from the manipulability of ``J`` (:mod:`vlink.controller.dls`)."""
        c = self.cfg
        return adaptive_damping(manipulability(J), c.manipulability_w0, c.lam_max, c.lam_min)

    def _solve_free(self, J: F64, twist: F64, lam: float, locked: NDArray[np.bool_]) -> F64:
        """Eq. (1), q̇ = J* K ẋ_M, with locked joints' columns removed."""
        if not locked.any():
            return dls_inverse(J, lam) @ twist
        Jl = J.copy()
        Jl[:, locked] = 0.0
        return dls_inverse(Jl, self._damping(Jl)) @ twist

    def _solve_shared(
        self,
        J: F64,
        twist: F64,
        lam: float,
        obs: Obstacles,
        p: F64,
        locked: NDArray[np.bool_],
        inspect: bool,
    ) -> tuple[F64, F64, F64 | None, tuple[F64, ...]]:
        """Eq. (5) with the weighted, stacked projection (module docstring).

        Returns ``(q̇_o (m+3k,), J_c, N or None, tips)``.
        """
        cfg, m, k = self.cfg, self.arm.nq, len(self.chains)
        n = m + 3 * k
        Jl, lam = self._locked_jacobian(J, lam, locked)
        qdot_d = np.zeros(n)
        qdot_d[:m] = cfg.m_gain * (dls_inverse(Jl, lam) @ twist)  # ΔH = M J* K ẋ_M, eq. (4)
        J_c, x_c, WJt, A, tips = self._constraint_system(Jl, twist, lam, obs, p)
        try:
            y = spd_solve(A, x_c - J_c @ qdot_d)
        except np.linalg.LinAlgError:  # lam_min = 0 and the constraint's rank lost
            A[np.diag_indices(len(x_c))] += 1e-8
            y = spd_solve(A, x_c - J_c @ qdot_d)
        qdot_o = qdot_d + WJt @ y
        N = np.eye(n) - WJt @ spd_solve(A, J_c) if inspect else None
        return qdot_o, J_c, N, tips

    def _locked_jacobian(self, J: F64, lam: float, locked: NDArray[np.bool_]) -> tuple[F64, float]:
        """J with the locked joints' columns removed, and its damping."""
        if not locked.any():
            return J, lam
        Jl = J.copy()
        Jl[:, locked] = 0.0
        return Jl, self._damping(Jl)

    def _constraint_system(
        self, Jl: F64, twist: F64, lam: float, obs: Obstacles, p: F64
    ) -> tuple[F64, F64, F64, F64, tuple[F64, ...]]:
        """``(J_c, ẋ_c, W⁻¹J_cᵀ, A = J_c W⁻¹ J_cᵀ + λ_c² I, tips)`` of the active chains."""
        cfg, m, k = self.cfg, self.arm.nq, len(self.chains)
        n = m + 3 * k
        rows = 3 * k + (3 if cfg.hold_orientation else 0)
        J_c, x_c = np.zeros((rows, n)), np.empty(rows)
        tips = []
        for i, (key, ch) in enumerate(self.chains.items()):
            r, J_th = ch.link_and_jacobian()
            tip = p + r
            tips.append(tip)
            J_c[3 * i : 3 * i + 3, :m] = Jl[:3]  # J_o = [J_v | J_θ], (3, m+3k)
            J_c[3 * i : 3 * i + 3, m + 3 * i : m + 3 * i + 3] = J_th
            p_obs, v_obs = obs[key]
            xv = cfg.drift_gain * (p_obs - tip) + v_obs  # ẋ_v of eq. (2)
            nv = norm3(xv)
            x_c[3 * i : 3 * i + 3] = (
                xv if nv <= cfg.drift_max_speed else xv * (cfg.drift_max_speed / nv)
            )
        if cfg.hold_orientation:  # orientation rows [J_ω | 0] with the hold target
            J_c[3 * k :, :m] = Jl[3:]
            x_c[3 * k :] = twist[3:]
        WJt = np.empty((n, rows))  # W⁻¹ J_cᵀ
        if cfg.arm_metric == "cartesian":  # W_arm = JᵀJ + μI
            W_arm = Jl.T @ Jl
            W_arm[np.diag_indices(m)] += cfg.arm_metric_reg
            WJt[:m] = spd_solve(W_arm, J_c[:, :m].T)
        else:
            WJt[:m] = J_c[:, :m].T
        WJt[m:] = J_c[:, m:].T * (1.0 / cfg.virtual_weight)
        A = J_c @ WJt
        # damped as the paper's J_o* of eq. (2), by the singular part of eq. (1)'s λ schedule
        # (module docstring): exact where the arm is regular, bounded speeds near a singularity
        A[np.diag_indices(rows)] += max(lam**2 - cfg.lam_min**2, 0.0)
        return J_c, x_c, WJt, A, tuple(tips)

    def _constraint_part(
        self, J: F64, twist: F64, lam: float, obs: Obstacles, p: F64, locked: NDArray[np.bool_]
    ) -> F64:
        """a = J_c^# ẋ_c (m+3k,): the part of eq. (5)'s q̇_o that serves the constraint."""
        Jl, lam = self._locked_jacobian(J, lam, locked)
        _, x_c, WJt, A, _ = self._constraint_system(Jl, twist, lam, obs, p)
        try:
            return WJt @ spd_solve(A, x_c)
        except np.linalg.LinAlgError:
            A[np.diag_indices(len(x_c))] += 1e-8
            return WJt @ spd_solve(A, x_c)
