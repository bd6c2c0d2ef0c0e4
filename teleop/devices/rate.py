"""Rate control: a deflection in [-1, 1] per axis becomes the tool's velocity.

    v_i = s · sign(a_i) · (|a_i| − b) / (1 − b)   where |a_i| > b, else 0

with ``s`` the scale [m/s] and ``b`` the deadband (a fraction of full deflection), so the
velocity starts from 0 at the deadband's edge and reaches ``s`` at full deflection
(:class:`vlink.teleop.config.RateControl`). Deflections are checked first: a value that is
not finite, or beyond ``limit`` (a device that sends garbage, not a hand), is a
:class:`~vlink.controller.protocols.DeviceError` naming the device and the axis.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlink.controller.protocols import DeviceError
from vlink.teleop.config import RateControl

F64 = NDArray[np.float64]


def checked_deflection(device: str, a: ArrayLike, limit: float = 1.05) -> F64:
    """``a`` (n,) as float64, each finite and within ``[-limit, limit]``, clipped to [-1, 1]."""
    x = np.asarray(a, dtype=np.float64).reshape(-1)
    bad = ~np.isfinite(x) | (np.abs(np.nan_to_num(x, nan=0.0)) > limit)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DeviceError(
            f"{device}: axis {i} reads {x[i]!r}, outside [-{limit:g}, {limit:g}]: "
            "the arm was stopped (a device sending garbage)"
        )
    return np.clip(x, -1.0, 1.0)


def rate_velocity(a: ArrayLike, rate: RateControl) -> F64:
    """The velocity (n,) [m/s] of deflections ``a`` (n,) in [-1, 1] (module docstring)."""
    x = np.asarray(a, dtype=np.float64)
    mag = np.abs(x)
    b = rate.deadband
    out = np.where(mag > b, np.sign(x) * (mag - b) / (1.0 - b), 0.0)
    return rate.scale_mps * out


def twist(v: ArrayLike) -> F64:
    """The (6,) twist of a linear velocity (3,) [m/s]: the paper holds the orientation."""
    out = np.zeros(6)
    out[:3] = np.asarray(v, dtype=np.float64).reshape(3)
    return out
