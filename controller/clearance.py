"""Capsule-to-ball clearances of the whole arm and their rates: the rows of the damper QP.

For capsule k (segment [A_k, B_k] in the world, radius ρ_k, fixed to joint j) and ball b
(centre c_b, radius r_b, velocity v_b), with P the point of the segment closest to c_b:

    d_kb = |P − c_b| − ρ_k − r_b                                    [m], < 0: penetration
    n_kb = (P − c_b) / |P − c_b|                                    (3,) unit, ball → link
    ḋ_kb = n_kbᵀ (J_P q̇ − v_b),   J_P = J_lin,j − [P − o_j]× J_ang,j   (3, m)

so the row is a_kb = n_kbᵀ J_lin,j + ((P − o_j) × n_kb)ᵀ J_ang,j (1, m) and ḋ = a q̇ − n·v_b.
The envelope theorem makes this the exact derivative of the distance wherever the closest
point is unique (a ball whose centre lies on the segment has none: n is then taken from the
joint's origin, and the row is still a valid rate of a lower bound).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vlink.controller.capsules import LinkCapsule

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Balls:
    """What the protection knows of the obstacles: centres (n, 3) [m], radii (n,) [m],
    velocities (n, 3) [m/s] and the extra margin (n,) [m] each one's uncertainty asks for."""

    centers: F64
    radii: F64
    velocities: F64
    inflation: F64

    @staticmethod
    def empty() -> Balls:
        z = np.zeros((0, 3))
        return Balls(z, np.zeros(0), z, np.zeros(0))

    def __len__(self) -> int:
        return len(self.radii)


@dataclass(frozen=True)
class Clearances:
    """Every capsule-ball pair: ``distance`` (K, n) [m] and the closest points (K, n, 3);
    :func:`rows` gives the rates of the pairs it is asked for."""

    distance: F64
    points: F64
    normals: F64


def segment_points(A: F64, B: F64, C: F64) -> F64:
    """Closest points (K, n, 3) of segments [A_k, B_k] (K, 3) to points C (n, 3)."""
    AB = B - A
    L2 = np.einsum("ij,ij->i", AB, AB)
    t = np.einsum("knj,kj->kn", C[None, :, :] - A[:, None, :], AB)
    t = np.clip(t / np.where(L2 > 0, L2, 1.0)[:, None], 0.0, 1.0)
    return A[:, None, :] + t[..., None] * AB[:, None, :]


def clearances(capsules: tuple[LinkCapsule, ...], oMi: list, balls: Balls) -> Clearances:
    """The clearances of every capsule to every ball at the placements ``oMi``."""
    K = len(capsules)
    A, B = np.empty((K, 3)), np.empty((K, 3))
    for k, c in enumerate(capsules):
        M = oMi[c.joint]
        A[k] = M.rotation @ c.a + M.translation
        B[k] = M.rotation @ c.b + M.translation
    rad = np.array([c.radius for c in capsules])
    P = segment_points(A, B, balls.centers)
    D = P - balls.centers[None, :, :]
    norm = np.sqrt(np.einsum("knj,knj->kn", D, D))
    safe = np.where(norm > 1e-12, norm, 1.0)
    # a centre within 1e-12 m of the segment has no direction: a zero normal, which
    # :func:`rows` turns away from the joint's origin (a tiny D would give a zero row)
    N = np.where((norm > 1e-12)[..., None], D / safe[..., None], 0.0)
    dist = norm - rad[:, None] - balls.radii[None, :]
    return Clearances(dist, P, N)


def rows(
    capsules: tuple[LinkCapsule, ...],
    oMi: list,
    J_joints: list,
    cl: Clearances,
    pairs: NDArray[np.int64],
    balls: Balls,
) -> tuple[F64, F64]:
    """``(a (p, m), n·v_b (p,))`` for the ``pairs`` (p, 2) of (capsule, ball) indices (module
    docstring): the clearance of pair i changes at ḋ_i = a_i q̇ − (n·v_b)_i."""
    ks, bs = pairs[:, 0], pairs[:, 1]
    joints = np.array([capsules[k].joint for k in ks], dtype=np.int64)
    J_all = np.stack(J_joints)[joints]  # (p, 6, m)
    origin = np.array([oMi[j].translation for j in joints]).reshape(-1, 3)
    P = cl.points[ks, bs]
    n = cl.normals[ks, bs].copy()
    flat = ~np.any(n, axis=1)
    if flat.any():  # centre on the segment: push away from the joint's origin
        away = P[flat] - origin[flat]
        n[flat] = away / np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-12)
    r = P - origin
    a = np.einsum("pi,pim->pm", n, J_all[:, :3]) + np.einsum(
        "pi,pim->pm", np.cross(r, n), J_all[:, 3:]
    )
    nv = np.einsum("pi,pi->p", n, balls.velocities[bs])
    return a, nv
