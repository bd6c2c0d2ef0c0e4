"""Which way round a ball: the side of the threshold sphere where the whole arm has room.

The head-on deadlock's bias (:func:`vlink.controller.shaping.tangential_bias`) needs a
direction on the sphere of radius d round the obstacle. A fixed one (up) lifts the wrist
into a second ball above the first, or the elbow into its range. At activation this picks
the direction by looking ahead: for each of ``n_dirs`` tangent directions t̂ (evenly spaced
on the tangent plane, the first one the preferred direction's projection), the tool is slid
``steps`` times ``step_m`` along t̂ on the sphere, the arm following by eq. (1)'s damped
least squares with the orientation held, and the look-ahead scores

    s(t̂) = min( min_kb (d_kb − u_b),  min_{b ≠ o} (|p′ − c_b| − d) )

the least capsule-ball clearance less each ball's inflation, and the tool's distance into
another ball's threshold sphere. A direction that takes the tool under the elevation guard,
or a joint past its range, scores −∞. The preferred direction wins ties within ``tie_m``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from vlink.controller.clearance import Balls, clearances
from vlink.controller.dls import dls_inverse
from vlink.controller.kinematics import ArmModel

F64 = NDArray[np.float64]


def tangent_basis(u: F64, preferred: F64) -> tuple[F64, F64]:
    """Orthonormal (e1, e2) of the plane normal to unit ``u``; e1 along ``preferred``'s
    projection (a fixed horizontal one where ``preferred`` is along ``u``)."""
    e1 = preferred - float(preferred @ u) * u
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.array([-u[1], u[0], 0.0]) if abs(u[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        e1 = e1 - float(e1 @ u) * u
    e1 = e1 / np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def roomy_direction(
    arm: ArmModel,
    q: F64,
    p_tool: F64,
    key: int,
    centers: dict[int, F64],
    balls: Balls,
    d: float,
    preferred: F64,
    min_elevation_rad: float,
    joint_margin_rad: float,
    step_m: float = 0.05,
    steps: int = 2,
    n_dirs: int = 8,
    tie_m: float = 0.01,
) -> F64:
    """The unit tangent direction (3,) of the module docstring for obstacle ``key``.

    ``centers`` maps every obstacle key to its centre (3,) [m]; ``balls`` holds the same
    obstacles for the clearance (with their inflation).
    """
    p_obs = centers[key]
    u = p_obs - p_tool
    nu = float(np.linalg.norm(u))
    if nu < 1e-9:
        return preferred / np.linalg.norm(preferred)
    u /= nu
    e1, e2 = tangent_basis(u, preferred)
    others = [c for k, c in centers.items() if k != key]
    sin_min = math.sin(min_elevation_rad)
    best, best_score, first_score = e1, -np.inf, -np.inf
    for i in range(n_dirs):
        phi = 2.0 * math.pi * i / n_dirs
        t_hat = math.cos(phi) * e1 + math.sin(phi) * e2
        score = _look_ahead(arm, q, p_tool, p_obs, t_hat, others, balls, d, sin_min,
                            joint_margin_rad, step_m, steps)  # fmt: skip
        if i == 0:
            first_score = score
        if score > best_score:
            best, best_score = t_hat, score
    if first_score >= best_score - tie_m:
        return e1
    return best


def _look_ahead(
    arm: ArmModel, q: F64, p: F64, p_obs: F64, t_hat: F64, others: list[F64], balls: Balls,
    d: float, sin_min: float, margin: float, step_m: float, steps: int,
) -> float:  # fmt: skip
    q_c, p_c = q.copy(), p.copy()
    twist = np.zeros(6)
    for _ in range(steps):
        rel = p_c - p_obs + step_m * t_hat
        target = p_obs + d * rel / np.linalg.norm(rel)
        if (target[2] - p_obs[2]) / d < sin_min:
            return -np.inf
        _, _, J = arm.kinematics(q_c)
        twist[:3] = target - p_c
        q_c = q_c + dls_inverse(J, 1e-3) @ twist
        if np.any(q_c > arm.q_max - margin) or np.any(q_c < arm.q_min + margin):
            return -np.inf
        p_c = target
    _, _, _, oMi, _ = arm.joint_kinematics(q_c)
    score = float(np.min(clearances(arm.capsules, oMi, balls).distance - balls.inflation))
    for c in others:
        score = min(score, float(np.linalg.norm(p_c - c)) - d)
    return score
