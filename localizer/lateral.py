"""Expected depth bias of a sphere under per-pixel lateral noise, and its removal.

The Kinect v2 model of ``vlink.data.kinect`` gives each pixel the depth of a neighbour
displaced by ``(du, dv) = round(N(0, σ²))`` (σ ≈ 1.6 px). On a plane facing the camera this
changes nothing; on a ball it does: the observed depth is, in expectation, the sphere's
depth map blurred by the displacement law, ``E[z_obs(u)] = Σ_δ w_δ z(u + δ)``, which is
``z(u) + ½ σ² ∇²z + …``, and ``∇²z > 0`` on a convex cap. The cap looks flatter, the fitted
radius grows and the centre moves back: about ``σ_m²/r`` at the cap's middle
(σ_m = σ z/f; 1 mm for a 5 cm ball at 1.6 m) and several times that towards the rim.

:func:`depth_bias` evaluates ``b(u) = E[z_obs(u)] - z(u)`` exactly for the current sphere
(ray-sphere depth at every displaced ray, weighted by the discrete law of the rounded
Gaussian); the fit subtracts it from the observed depths and refines again. Pixels whose
displaced rays can miss the sphere (near the rim) would carry background depth and are
dropped.
"""

from __future__ import annotations

from functools import lru_cache
from math import erf, sqrt

import numpy as np


@lru_cache(maxsize=16)
def displacement_law(sigma_px: float, min_weight: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Integer displacements (M, 2) [px] and weights (M,) of ``round(N(0, σ²))`` in u and v.

    ``P(k) = Φ((k + ½)/σ) - Φ((k - ½)/σ)``; 2-D weights are products, those under
    ``min_weight`` dropped, the rest renormalised.
    """
    kmax = max(int(np.ceil(4 * sigma_px)), 1)
    ks = np.arange(-kmax, kmax + 1)
    cdf = np.array([0.5 * (1 + erf((k + 0.5) / (sigma_px * sqrt(2)))) for k in ks])
    cdf_lo = np.array([0.5 * (1 + erf((k - 0.5) / (sigma_px * sqrt(2)))) for k in ks])
    p = cdf - cdf_lo
    du, dv = np.meshgrid(ks, ks, indexing="ij")
    w = np.outer(p, p)
    keep = w >= min_weight
    w = w[keep] / w[keep].sum()
    return np.stack([du[keep], dv[keep]], axis=1).astype(np.float64), w


def sphere_depth(d: np.ndarray, c: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Depth along rays ``d`` (..., 3) with unit z to the near side of a sphere, and hit mask."""
    a = np.einsum("...k,...k->...", d, d)
    b = d @ c
    disc = b * b - a * (c @ c - r * r)
    hit = disc >= 0
    t = (b - np.sqrt(np.where(hit, disc, 0.0))) / a
    return t, hit & (t > 0)


def depth_bias(
    points: np.ndarray,
    c: np.ndarray,
    r: float,
    sigma_px: float,
    fx: float,
    fy: float,
    max_miss: float = 0.02,
    min_weight: float = 1e-3,
) -> tuple[np.ndarray, np.ndarray]:
    """``b_i = E[z_obs] - z`` [m] at each point's pixel for the sphere ``(c, r)``, and usable mask.

    Args:
        points: (N, 3) camera-frame points (their rays are ``p / p_z``).
        c, r: current sphere [m]; sigma_px: lateral displacement σ [px]; fx, fy: focal [px].
        max_miss: points whose displaced rays miss the sphere with more weight are unusable.
        min_weight: displacements of smaller probability are left out (the default keeps
            69 of them at σ = 1.6 px and underestimates the bias by about 7 %).
    """
    off, w = displacement_law(float(sigma_px), min_weight)
    d0 = points / points[:, 2:3]  # (N, 3), unit z
    z0, hit0 = sphere_depth(d0, c, r)
    # displaced rays d = d0 + (du/fx, dv/fy, 0) with unit z: sphere_depth on their x and y as
    # (N, M) arrays, in place (no (N, M, 3) array; this is the fit's largest array work)
    dx = d0[:, 0:1] + (off[:, 0] / fx)[None, :]  # (N, M)
    dy = d0[:, 1:2] + (off[:, 1] / fy)[None, :]
    a = dx * dx
    a += dy * dy
    a += 1.0  # |d|²
    b = np.multiply(dx, c[0], out=dx)
    b += np.multiply(dy, c[1], out=dy)
    b += c[2]  # d·c
    disc = b * b
    disc -= np.multiply(a, c @ c - r * r, out=dy)  # b² - |d|² (|c|² - r²)
    hit = disc >= 0
    np.maximum(disc, 0.0, out=disc)
    z = np.subtract(b, np.sqrt(disc, out=disc), out=b)
    z /= a  # (N, M) depth of each displaced ray
    hit &= z > 0
    miss = (~hit) @ w  # (N,) weight of the rays that miss
    ez = np.multiply(z, hit, out=z) @ w / np.maximum(1.0 - miss, 1e-9)
    return ez - z0, hit0 & (miss <= max_miss)


_COS_85 = float(np.cos(np.deg2rad(85.0)))


def kinect_sigma(
    points: np.ndarray, c: np.ndarray, r: float, sigma_px: float, f: float
) -> np.ndarray:
    """(N,) standard deviation [m] of each point's residual about the sphere ``(c, r)``.

    ``σ_i² = σ_z(z, θ)² + (σ_px z / f)² sin²θ + q²/12``: the Kinect v2 axial noise
    (Fankhauser et al. 2015, docs/design.md:
    ``σ_z[mm] = 1.5 − 0.5z + 0.3z² + 0.1 z^1.5 θ²/(π/2 − θ)²``),
    the lateral displacement seen along the surface normal (a point moved sideways by ``s``
    leaves a sphere by ``s sin θ``), and 1 mm quantisation (q = 1 mm). θ: incidence angle at
    the point for the current sphere, clipped to 85 deg.
    """
    q = points - c
    qq, pp = np.einsum("nk,nk->n", q, q), np.einsum("nk,nk->n", points, points)
    cos_t = -np.einsum("nk,nk->n", q, points) / np.maximum(np.sqrt(qq * pp), 1e-12)
    th = np.arccos(np.clip(cos_t, _COS_85, 1.0))
    z = points[:, 2]
    ax_mm = 1.5 - 0.5 * z + 0.3 * z**2 + 0.1 * z**1.5 * th**2 / (np.pi / 2 - th) ** 2
    lat = sigma_px * z / f * np.sin(th)
    return np.sqrt((ax_mm * 1e-3) ** 2 + lat**2 + 1e-6 / 12)
