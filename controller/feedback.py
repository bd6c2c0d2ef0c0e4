"""Eq. (6): the damper force rendered on the master while the avoidance is active.

    F_m = −K_m ẋ_M,    K_m ∈ R^{3x6} positive diagonal (acts on the linear part), [N·s/m]

It tells the operator that the robot is steering round an obstacle (the slave's motion is
decoupled from the master's). The force is saturated to the device, keeping its
direction: an Omega.7 gives at most 12 N (and about 30 N·s/m of damping).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def damper_force(xdot_master: ArrayLike, damping: ArrayLike, f_max: float) -> F64:
    """F_m (3,) [N] for the master's twist ``xdot_master`` (6,) or velocity (3,) [m/s].

    Args:
        damping: (3,) diagonal of K_m [N·s/m], each > 0.
        f_max: device saturation [N]; the force is scaled down to this norm.
    """
    v = np.asarray(xdot_master, dtype=np.float64)[:3]
    F = -np.asarray(damping, dtype=np.float64) * v
    n = float(np.linalg.norm(F))
    if n > f_max:
        F *= f_max / n
    return F
