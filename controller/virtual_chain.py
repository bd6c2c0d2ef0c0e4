"""The virtual chain: three virtual revolute joints at the tool point and a virtual link.

The paper (sec. 2.1, Fig. 1) augments the arm with three virtual joints at the end-effector
and a virtual link of fixed length d (the threshold); the link's tip, the virtual
end-effector, is placed on the obstacle centre when the avoidance activates.

Parametrisation (world frame, metres, radians). The chain's base is the tool point; its
axes are fixed in the world (the base translates with the tool but does not turn with
it; the orientation task keeps the tool's rotation still anyway). With the anchor
rotation R_a and the virtual joint angles θ = (θ₁, θ₂, θ₃) about z, y', x'':

    R(θ) = R_a Rz(θ₁) Ry(θ₂) Rx(θ₃),   r(θ) = d R(θ) ê,   p_tip = p_tool(q) + r(θ)

with ê = (1, 1, 1)/√3, so that every virtual joint moves the tip (ê along a joint axis
would make that joint idle). The tip's linear-velocity Jacobian of the augmented robot
(m + 3 joints) is

    J_o = [ J_v(q) | J_θ(θ) ]            (3, m+3)
    J_θ = [ a₁ × r, a₂ × r, a₃ × r ]     (3, 3), aᵢ the world axes of the virtual joints

J_θ has rank 2 (the tip of a spherical joint moves on the sphere |r| = d); the arm's
J_v supplies the radial direction, so J_o has rank 3 and its null space holds exactly the
motions that keep the tool on the sphere of radius d round the tip while the tip stays
still. The tool-to-tip distance is exactly d by construction; only the tip can drift.

Re-anchoring: when |θ| exceeds ``reanchor_rad`` the chain folds θ into R_a (R_a ← R(θ),
θ ← 0). The tip and the link do not move; J_θ stays well conditioned (no gimbal lock).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vlink.errors import InputError

F64 = NDArray[np.float64]

#: Direction of the virtual link in the last virtual joint's frame.
LINK_DIR = np.full(3, 1.0 / np.sqrt(3.0))
_EZ, _EY, _EX = np.array([0.0, 0, 1]), np.array([0.0, 1, 0]), np.array([1.0, 0, 0])


def cross(a: F64, b: F64) -> F64:
    """a × b for two (3,) vectors (numpy's ``cross`` is ~10x slower at this size)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def rot_x(a: float) -> F64:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> F64:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(a: float) -> F64:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rotation_between(a: ArrayLike, b: ArrayLike) -> F64:
    """The smallest rotation (3, 3) that turns direction ``a`` into direction ``b``."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    v, c = cross(a, b), float(a @ b)
    if c < -1.0 + 1e-12:  # opposite: half a turn about any axis normal to a
        axis = cross(a, _EX if abs(a[0]) < 0.9 else _EY)
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


class VirtualChain:
    """One virtual chain (3 joints + link of length ``d`` [m]) anchored at activation.

    Args:
        p_tool: (3,) tool point at activation [m].
        p_obstacle: (3,) obstacle centre at activation [m]; the link points at it.
        d: virtual link length [m] (the threshold).
        reanchor_rad: fold θ into the anchor when |θ| exceeds this [rad].
    """

    def __init__(
        self, p_tool: ArrayLike, p_obstacle: ArrayLike, d: float, reanchor_rad: float = 0.5
    ) -> None:
        if not d > 0:
            raise InputError(f"virtual link length must be > 0, got {d}")
        direction = np.asarray(p_obstacle, dtype=np.float64) - np.asarray(p_tool, dtype=float)
        if not np.linalg.norm(direction) > 1e-9:
            direction = -_EZ  # tool exactly on the centre: point the link down
        self.d = float(d)
        self.R_anchor = rotation_between(LINK_DIR, direction)
        self.theta = np.zeros(3)
        self.reanchor_rad = float(reanchor_rad)
        self.n_reanchors = 0

    def rotation(self, theta: ArrayLike | None = None) -> F64:
        """R(θ) = R_a Rz(θ₁) Ry(θ₂) Rx(θ₃), (3, 3)."""
        t = self.theta if theta is None else np.asarray(theta, dtype=np.float64)
        return self.R_anchor @ rot_z(t[0]) @ rot_y(t[1]) @ rot_x(t[2])

    def link(self, theta: ArrayLike | None = None) -> F64:
        """r(θ) (3,): the virtual link from the tool point to the tip, world frame [m]."""
        return self.d * (self.rotation(theta) @ LINK_DIR)

    def tip(self, p_tool: ArrayLike, theta: ArrayLike | None = None) -> F64:
        """p_tip = p_tool + r(θ), (3,) [m]."""
        return np.asarray(p_tool, dtype=np.float64) + self.link(theta)

    def jacobian_theta(self, theta: ArrayLike | None = None) -> F64:
        """J_θ = ∂p_tip/∂θ = [a₁ × r, a₂ × r, a₃ × r], (3, 3) [m/rad]."""
        return self.link_and_jacobian(theta)[1]

    def link_and_jacobian(self, theta: ArrayLike | None = None) -> tuple[F64, F64]:
        """``(r (3,), J_θ (3, 3))`` in one pass (the control step's hot path)."""
        t = self.theta if theta is None else np.asarray(theta, dtype=np.float64)
        Rz = self.R_anchor @ rot_z(t[0])
        Rzy = Rz @ rot_y(t[1])
        r = self.d * (Rzy @ (rot_x(t[2]) @ LINK_DIR))
        J = np.empty((3, 3))
        J[:, 0] = cross(self.R_anchor[:, 2], r)  # a₁ = R_a ẑ
        J[:, 1] = cross(Rz[:, 1], r)  # a₂ = R_a Rz ŷ
        J[:, 2] = cross(Rzy[:, 0], r)  # a₃ = R_a Rz Ry x̂
        return r, J

    def integrate(self, theta_dot: ArrayLike, dt: float) -> None:
        """θ ← θ + θ̇ dt, then re-anchor if |θ| grew past ``reanchor_rad``."""
        self.theta = self.theta + np.asarray(theta_dot, dtype=np.float64) * dt
        if np.max(np.abs(self.theta)) > self.reanchor_rad:
            self.R_anchor = self.rotation()
            self.theta = np.zeros(3)
            self.n_reanchors += 1


def augmented_jacobian(J_v: ArrayLike, chains: list[VirtualChain]) -> F64:
    """Stacked tip Jacobians of k chains, (3k, m+3k): chain i's rows are [J_v, 0.., J_θi, ..0]."""
    J_v = np.asarray(J_v, dtype=np.float64)
    m, k = J_v.shape[1], len(chains)
    J_o = np.zeros((3 * k, m + 3 * k))
    for i, ch in enumerate(chains):
        J_o[3 * i : 3 * i + 3, :m] = J_v
        J_o[3 * i : 3 * i + 3, m + 3 * i : m + 3 * i + 3] = ch.link_and_jacobian()[1]
    return J_o
