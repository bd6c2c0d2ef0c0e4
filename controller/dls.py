"""Eq. (1): damped-least-squares teleoperation, q̇ = J* K ẋ_M, with an orientation hold.

``J* = Jᵀ (J Jᵀ + λ² I)⁻¹`` (m x 6) is the damped least-squares inverse of the 6 x m tool
Jacobian J. Far from singularities (λ → 0) it is the Moore-Penrose pseudo-inverse; at a
singularity it stays bounded: each singular value σ of J maps to σ / (σ² + λ²) ≤ 1 / (2λ).

The damping follows the manipulability w = sqrt(det(J Jᵀ)) (Nakamura and Hanafusa 1986):
λ² = λ_min² + λ_max² (1 − w / w₀)² when w < w₀, else λ_min². Away from singular poses the
law is then (almost) the exact pseudo-inverse; near one it trades tracking for bounded
joint speeds.

The commanded twist K ẋ_M is 6-D: its linear part is the master's velocity times the
scale k_lin; its angular part is *not* the operator's but an orientation-hold correction
ω = k_ori log(R_des R_toolᵀ) [rad/s] (world frame), so the tool keeps the orientation it
had when teleoperation started (the paper keeps the tool orientation constant).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from vlink.errors import InputError

F64 = NDArray[np.float64]


def spd_solve(A: F64, B: F64) -> F64:
    """Solve A X = B for a symmetric positive definite A (Cholesky, LAPACK ``dposv``).

    At these sizes (6x6, 7x7) ``dposv`` costs a quarter of ``np.linalg.solve``; when A is
    not positive definite (a rank-deficient constraint) it falls back to the LU solve,
    which raises ``LinAlgError`` if A is singular.
    """
    _, x, info = lapack.dposv(A, B)
    if info != 0:
        return np.linalg.solve(A, B)
    return x


def dls_inverse(J: ArrayLike, lam: float) -> F64:
    """Damped least-squares inverse ``J* = Jᵀ (J Jᵀ + λ² I)⁻¹``.

    Args:
        J: (r, n) Jacobian.
        lam: damping λ ≥ 0 (λ = 0 needs J of full row rank).

    Returns:
        (n, r) J*.
    """
    J = np.asarray(J, dtype=np.float64)
    if J.ndim != 2:
        raise InputError(f"J must be 2-D, got shape {J.shape}")
    if not lam >= 0:
        raise InputError(f"damping must be >= 0, got {lam}")
    A = J @ J.T
    A[np.diag_indices(J.shape[0])] += lam * lam
    return spd_solve(A, J).T  # A symmetric: (A⁻¹ J)ᵀ = Jᵀ A⁻¹


def manipulability(J: ArrayLike) -> float:
    """Yoshikawa's manipulability ``w = sqrt(det(J Jᵀ))`` (0 at a singularity)."""
    J = np.asarray(J, dtype=np.float64)
    L, info = lapack.dpotrf(J @ J.T)  # det(JJᵀ) = prod(diag(L))²
    return 0.0 if info != 0 else float(np.prod(np.diag(L)))


def adaptive_damping(w: float, w0: float, lam_max: float, lam_min: float = 0.0) -> float:
    """λ from the manipulability ``w``: λ² = λ_min² + λ_max² (1 − w/w₀)² below ``w0``."""
    if w >= w0:
        return lam_min
    return float(np.sqrt(lam_min**2 + lam_max**2 * (1.0 - w / w0) ** 2))


def orientation_error(R_des: ArrayLike, R: ArrayLike) -> F64:
    """Rotation vector [rad] (world frame) taking ``R`` to ``R_des``: ``log(R_des Rᵀ)``, (3,)."""
    return pin.log3(np.asarray(R_des, dtype=np.float64) @ np.asarray(R, dtype=np.float64).T)


def teleop_twist(v_lin: ArrayLike, R_des: ArrayLike, R: ArrayLike, k_ori: float) -> F64:
    """The commanded twist ``K ẋ_M`` (6,): linear [m/s] and orientation-hold angular [rad/s]."""
    out = np.empty(6)
    out[:3] = v_lin
    out[3:] = k_ori * orientation_error(R_des, R)
    return out


def dls_qdot(J: ArrayLike, twist: ArrayLike, lam: float) -> F64:
    """Eq. (1): ``q̇ = J* twist`` (m,) [rad/s] for a (6,) commanded twist."""
    return dls_inverse(J, lam) @ np.asarray(twist, dtype=np.float64)
