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
