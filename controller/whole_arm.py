"""Whole-arm protection: a velocity-damper QP that keeps every link and the tool off every ball.

The paper's virtual chain (eq. 5) keeps the *tool point* at d from an obstacle centre;
nothing in it keeps the wrist, forearm or elbow off the ball. This filter runs after eq. (1)
or (5) on the command q̇_nom they give, and returns the joint velocity closest to it that
no capsule-ball pair (:mod:`vlink.controller.clearance`) violates the velocity damper of
Faverjon and Tournassoud (1987) for:

    ḋ_kb ≥ −ξ (d_kb − d_s,b) / (d_i,b − d_s,b)        for every pair with d_kb < d_i,b

ξ ``approach_speed`` [m/s], d_s,b = ``margin_m`` + u_b and d_i,b = ``influence_m`` + u_b,
u_b the ball's uncertainty inflation (its estimate's σ and age, :mod:`vlink.controller.shared`).
In continuous time a pair inside the band then closes no faster than exponentially towards
d_s and never crosses it; a pair already inside d_s (a noisy estimate, a ball thrown at the
arm) is asked to open again. The QP is

    min  ½ (q̇ − q̇_nom)ᵀ H (q̇ − q̇_nom),   H = J_vᵀ J_v + w_ω J_ωᵀ J_ω + ε I      (m, m)
    s.t. −a_kb q̇ ≤ ξ (d_kb − d_s,b)/(d_i,b − d_s,b) − n_kb·v_b      (the dampers)
         max(−q̇_max, (q_min + δ − q)/dt)⁻ ≤ q̇ ≤ min(q̇_max, (q_max − δ − q)/dt)⁺

so the tool's twist (J the 6 x m tool Jacobian) is what it costs to give up, and motion of
the arm that leaves the tool where it is (the elbow's null space) costs only ε: the arm's
redundancy goes first, the operator's task last. The bounds are the joint speeds and the
range band δ that eq. (1)'s locking keeps (:mod:`vlink.controller.limits`).

Where q̇_nom already meets every row and bound, it is returned unchanged, bit for bit: the
filter is the identity wherever only the tool's virtual chain is at work. Where no q̇ meets
every damper (a ball faster than the arm can flee, a joint at its range), a slack per row
(weight ρ = 10⁶) gives the motion that violates them least. The QP is solved by quadprog
(dense Goldfarb-Idnani: exact, deterministic), called directly in qpsolvers' problem form.

What the protection took away from the tool, v_lost = J_v (q̇_nom − q̇) [m/s], is what the
master renders a force against (``block_gain``): the operator feels the blocked direction,
and backing out (a command that opens every damper) is never refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import quadprog
from numpy.typing import NDArray

from vlink.controller.clearance import Balls, clearances, rows
from vlink.controller.config import WholeArmConfig
from vlink.controller.kinematics import ArmModel

F64 = NDArray[np.float64]
SLACK_WEIGHT = 1e6
TOL = 1e-12


@dataclass(frozen=True)
class FilterResult:
    """What the filter did in one step.

    ``qdot`` (m,) [rad/s]; ``binding``: the QP changed q̇_nom; ``relaxed``: no motion met
    every damper, the least-violating one was taken; ``min_clearance_m``: the least
    capsule-ball clearance now (inf without balls); ``closest``: its (capsule, ball)
    indices or None; ``v_lost`` (3,): the tool velocity given up [m/s].
    """

    qdot: F64
    binding: bool
    relaxed: bool
    min_clearance_m: float
    closest: tuple[int, int] | None
    v_lost: F64


def solve_qp(P: F64, c: F64, G: F64, h: F64, lb: F64, ub: F64) -> F64 | None:
    """min ½xᵀPx + cᵀx s.t. Gx ≤ h, lb ≤ x ≤ ub, by quadprog (qpsolvers' problem form); None
    where infeasible. The bounds are stacked as rows here, as qpsolvers' quadprog interface
    does, without its per-call conversions (a third of the step's time in clutter)."""
    n = len(c)
    C = np.vstack([-G, np.eye(n), -np.eye(n)]).T
    b = np.concatenate([-h, lb, -ub])
    try:
        return np.asarray(quadprog.solve_qp(P, -c, C, b)[0], dtype=np.float64)
    except ValueError:  # "constraints are inconsistent, no solution"
        return None


class WholeArmFilter:
    """The damper QP of the module docstring for one arm.

    Args:
        arm: the kinematic model (its :attr:`~ArmModel.capsules` are the geometry).
        cfg: the protection's gains and margins.
        joint_margin_rad: the range band δ that eq. (1)'s joint locking keeps [rad].
    """

    def __init__(self, arm: ArmModel, cfg: WholeArmConfig, joint_margin_rad: float) -> None:
        self.arm, self.cfg = arm, cfg
        self.capsules = arm.capsules
        self.margin = float(joint_margin_rad)

    def __call__(
        self,
        q: F64,
        qdot_nom: F64,
        J: F64,
        oMi: list,
        J_joints: list,
        balls: Balls,
        dt: float,
    ) -> FilterResult:
        """Filter ``qdot_nom`` (m,) at ``q`` (m,); ``J`` (6, m) the tool Jacobian, ``oMi`` and
        ``J_joints`` the joints' placements and Jacobians (:meth:`ArmModel.joint_kinematics`)."""
        m = len(q)
        none = np.zeros(3)
        if not len(balls):
            return FilterResult(qdot_nom, False, False, np.inf, None, none)
        cfg = self.cfg
        cl = clearances(self.capsules, oMi, balls)
        k, b = np.unravel_index(int(np.argmin(cl.distance)), cl.distance.shape)
        d_min, closest = float(cl.distance[k, b]), (int(k), int(b))
        d_s = cfg.margin_m + balls.inflation  # (n,)
        d_i = cfg.influence_m + balls.inflation
        near = np.argwhere(cl.distance < d_i[None, :])
        lb = np.minimum(np.maximum(-self.arm.qd_max, (self.arm.q_min + self.margin - q) / dt), 0.0)
        ub = np.maximum(np.minimum(self.arm.qd_max, (self.arm.q_max - self.margin - q) / dt), 0.0)
        if not len(near):
            return FilterResult(qdot_nom, False, False, d_min, closest, none)
        a, nv = rows(self.capsules, oMi, J_joints, cl, near, balls)
        dist = cl.distance[near[:, 0], near[:, 1]]
        ds, di = d_s[near[:, 1]], d_i[near[:, 1]]
        G = -a
        h = cfg.approach_speed * (dist - ds) / (di - ds) - nv
        if (
            np.all(G @ qdot_nom <= h + TOL)
            and np.all(qdot_nom >= lb - 1e-9)
            and np.all(qdot_nom <= ub + 1e-9)
        ):
            return FilterResult(qdot_nom, False, False, d_min, closest, none)
        H = J[:3].T @ J[:3] + cfg.orientation_weight * (J[3:].T @ J[3:])
        H[np.diag_indices(m)] += cfg.nullspace_weight
        x = solve_qp(H, -H @ qdot_nom, G, h, lb, ub)
        relaxed = x is None
        if x is None:
            x = self._relaxed(H, qdot_nom, G, h, lb, ub)
        v_lost = J[:3] @ (qdot_nom - x)
        return FilterResult(x, True, relaxed, d_min, closest, v_lost)

    @staticmethod
    def _relaxed(H: F64, qdot_nom: F64, G: F64, h: F64, lb: F64, ub: F64) -> F64:
        """The QP with a slack s ≥ 0 per damper row, ρ ‖s‖²/2 added: always feasible."""
        m, p = H.shape[0], G.shape[0]
        P = np.zeros((m + p, m + p))
        P[:m, :m] = H
        P[m:, m:] = SLACK_WEIGHT * np.eye(p)
        c = np.concatenate([-H @ qdot_nom, np.zeros(p)])
        G2 = np.hstack([G, -np.eye(p)])
        lo = np.concatenate([lb, np.zeros(p)])
        hi = np.concatenate([ub, np.full(p, 1e6)])
        x = solve_qp(P, c, G2, h, lo, hi)
        if x is None:  # bounds alone are always consistent (lb ≤ 0 ≤ ub): hold still
            return np.zeros(m)
        return x[:m]
