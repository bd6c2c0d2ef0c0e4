"""Joint limits: speed scaling that keeps the command's direction, and range locking.

Speed (docs/design.md, "Limits"): a command over any joint's speed limit is scaled *as a
whole*, q̇ ← q̇ / s with s = max_i |q̇_i| / q̇_max,i, so its direction (and with it the
Cartesian direction of the tool and every constraint J q̇ = 0) is kept.

Range: a joint within ``margin`` [rad] of a limit whose command would carry it further
is *locked* for that step (its Jacobian column zeroed, its velocity held at 0) and the
law is solved again for the others; :func:`clamp_step` is the last guard that keeps
q inside the range whatever happens.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def speed_scale(qdot: ArrayLike, qd_max: ArrayLike) -> float:
    """s = max_i |q̇_i| / q̇_max,i (≤ 1 means within the limits)."""
    return float(np.max(np.abs(np.asarray(qdot)) / np.asarray(qd_max)))


def scale_to_limits(qdot: ArrayLike, qd_max: ArrayLike, extra: ArrayLike | None = None):
    """Scale ``qdot`` (m,) (and ``extra``, e.g. the virtual joints) by one factor ≤ 1.

    Returns ``(qdot_scaled, extra_scaled, factor)`` with ``factor = min(1, 1/s)``.
    """
    qdot = np.asarray(qdot, dtype=np.float64)
    s = speed_scale(qdot, qd_max)
    f = 1.0 if s <= 1.0 else 1.0 / s
    ex = None if extra is None else np.asarray(extra, dtype=np.float64) * f
    return qdot * f, ex, f


def priority_scale(a: ArrayLike, b: ArrayLike, limit: ArrayLike) -> tuple[F64, float]:
    """``(a + s b, s)`` with the largest s in [0, 1] for which |a + s b| ≤ ``limit``
    elementwise: ``a`` keeps priority and only ``b`` is slowed. Where ``a`` alone exceeds
    the limit (near a singularity, where the damped constraint asks for more than the arm
    can give), a + b is scaled as a whole, its direction kept, and s is that factor."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    L = np.asarray(limit, dtype=np.float64)
    if np.any(np.abs(a) > L):
        f = float(min(1.0, np.min(L / np.maximum(np.abs(a + b), 1e-300))))
        return (a + b) * f, f
    s = 1.0
    nz = b != 0
    if nz.any():
        room = (np.sign(b[nz]) * L[nz] - a[nz]) / b[nz]
        s = float(np.clip(np.min(room), 0.0, 1.0))
    return a + s * b, s


def joints_to_lock(
    q: ArrayLike, qdot: ArrayLike, dt: float, q_min: ArrayLike, q_max: ArrayLike, margin: float
) -> NDArray[np.bool_]:
    """Joints (m,) bool whose next step ``q + q̇ dt`` would enter the ``margin`` band outward."""
    q_next = np.asarray(q) + np.asarray(qdot) * dt
    qdot = np.asarray(qdot)
    hi = (q_next > np.asarray(q_max) - margin) & (qdot > 0)
    lo = (q_next < np.asarray(q_min) + margin) & (qdot < 0)
    return hi | lo


def clamp_step(q: ArrayLike, q_min: ArrayLike, q_max: ArrayLike) -> F64:
    """q clipped to its range (the last guard after integration)."""
    return np.clip(np.asarray(q, dtype=np.float64), q_min, q_max)
