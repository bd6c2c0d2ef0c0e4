"""Shaping the operator's command near an obstacle (beyond the paper): pure functions.

All vectors are world-frame (3,) velocities [m/s] or positions [m].

- :func:`sanitize_command`: a non-finite master command, or one beyond
  :data:`ABSURD_SPEED`, becomes zero (status ``"rejected"``); one faster than the limit is
  scaled down to it, keeping its direction (``"clipped"``); otherwise ``"ok"``.
- :func:`guard_elevation`: the virtual link protects the tool point only, and the arm
  hangs above a down-pointing tool, so sliding *under* a ball would bring the tool's body
  and the wrist into it. Below ``min_elevation`` (the tool's elevation angle seen from the
  obstacle centre) the tangential component that would take the tool lower still is
  removed; the tool goes round the side or over instead.
- :func:`tangential_bias`: the head-on deadlock. When the command pushes in (inward speed
  v_r > 0) with a small tangential part, |v_t| < β v_r, the bias b = (β v_r − |v_t|) t̂
  is added, t̂ the fixed ``direction`` (default up: over the ball, where the arm has room)
  projected on the tangent plane of the sphere. It is deterministic: the same command at
  the same place gives the same bias. Heading straight at the centre, the tool slides at
  β v_r; a goal inside the sphere gives a rest point beside it rather than a deadlock.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
_DOWN = np.array([0.0, 0.0, -1.0])

#: A master speed [m/s] beyond which a finite reading is a fault, not a fast hand.
ABSURD_SPEED = 1e6


def norm3(v: F64) -> float:
    """Euclidean norm of a (3,) vector (faster than ``np.linalg.norm`` at this size)."""
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def sanitize_command(x: F64, max_speed: float) -> tuple[F64, str]:
    """The linear part (3,) of a master command (3,) or (6,), made safe; and its status."""
    if not np.all(np.isfinite(x)):
        return np.zeros(3), "rejected"
    v = x[:3].copy()
    n = math.hypot(v[0], v[1], v[2])
    if n > ABSURD_SPEED:  # no device moves a megametre a second: a broken reading
        return np.zeros(3), "rejected"
    if n > max_speed:
        return v * (max_speed / n), "clipped"
    return v, "ok"


def guard_elevation(v: F64, p_tool: F64, p_obs: F64, min_elevation_rad: float) -> F64:
    """``v`` without the part that takes the tool further under the ball (module docstring)."""
    if min_elevation_rad <= -math.pi / 2 + 1e-9:
        return v
    rel = p_tool - p_obs
    n = norm3(rel)
    if n < 1e-9 or rel[2] / n > math.sin(min_elevation_rad):
        return v
    e = rel / n
    down = _DOWN + e[2] * e  # −ẑ projected on the tangent plane
    nd = norm3(down)
    if nd < 1e-9:
        return v
    down /= nd
    s = float(v @ down)
    return v - s * down if s > 0 else v


def tangential_bias(v: F64, p_tool: F64, p_obs: F64, beta: float, direction: F64) -> F64:
    """The bias b (3,) against the head-on deadlock (module docstring); zeros if not needed."""
    u = p_obs - p_tool
    n = norm3(u)
    if beta <= 0 or n < 1e-9:
        return np.zeros(3)
    u = u / n
    v_r = float(v @ u)
    v_t = v - v_r * u
    nt = norm3(v_t)
    if v_r <= 0 or nt >= beta * v_r:
        return np.zeros(3)
    t_dir = direction - float(direction @ u) * u
    nd = norm3(t_dir)
    if nd < 1e-6:  # the preferred direction is along u: take a fixed horizontal normal
        t_dir = np.array([-u[1], u[0], 0.0]) if abs(u[2]) < 0.9 else np.array([1.0, 0, 0])
        t_dir -= float(t_dir @ u) * u
        nd = norm3(t_dir)
    return (beta * v_r - nt) / nd * t_dir
