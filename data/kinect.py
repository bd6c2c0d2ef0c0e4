"""Kinect v2 depth noise, applied to a clean rendered depth image.

The parts, each switched by its section of :class:`~vlink.data.config.NoiseConfig`
(``noise.enabled=false`` turns them all off), applied in this order:

1. **Lateral noise**: each pixel takes the depth of a neighbour displaced by
   ``round(N(0, sigma_px))`` in u and v (the edge jitter of a time-of-flight camera; ~1.6 px).
   It moves depth edges; on a surface facing the camera it changes nothing.
2. **Flying pixels**: a pixel on a depth edge (a 4-neighbour more than ``edge_threshold_m``
   away) takes, with probability ``prob``, a depth between its own and that neighbour's,
   ``z + t (z_nb - z)``, ``t ~ U(0, 1)`` (mixed returns of a ToF pixel straddling the edge).
3. **Axial noise**: ``z += N(0, sigma_z(z, theta))`` with the model fitted by Fankhauser et
   al. (ICAR 2015) for the Kinect v2 (:func:`axial_sigma`), ``theta`` the incidence angle
   between the surface normal and the viewing ray.
4. **Dropouts**: 0 (no return) outside ``[min_range_m, max_range_m]`` (0.5..4.5 m), where
   ``theta > max_incidence_deg`` (grazing surfaces) and at random with ``random_prob``.
5. **Quantisation**: rounded to ``step_m`` (1 mm, as the uint16 files store it).

The incidence angle comes from the clean depth's normals (:func:`incidence_angle`), so the
runtime can call :func:`apply_kinect_noise` on any simulated frame.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from vlink.data.config import NoiseConfig
from vlink.errors import InputError
from vlink.geometry import check_K

F32 = NDArray[np.float32]


def axial_sigma(
    z: NDArray[np.floating] | float, theta: NDArray[np.floating] | float
) -> NDArray[np.floating]:
    """Axial (depth) noise standard deviation of the Kinect v2 [m].

        sigma_z [mm] = 1.5 - 0.5 z + 0.3 z^2 + 0.1 z^1.5 theta^2 / (pi/2 - theta)^2

    with ``z`` [m] the depth and ``theta`` [rad] the incidence angle (Fankhauser et al. 2015).
    ``theta`` is clipped to 89.9 deg. float32 inputs give float32 (speed), others float64.

    >>> round(float(axial_sigma(1.0, 0.0)) * 1000, 3)
    1.3
    """
    z = np.asarray(z)
    theta = np.asarray(theta)
    dt = np.float32 if z.dtype == theta.dtype == np.float32 else np.float64
    z = z.astype(dt, copy=False)
    th = np.clip(theta.astype(dt, copy=False), 0, dt(np.deg2rad(89.9)))
    g = th / (dt(np.pi / 2) - th)
    mm = 1.5 - 0.5 * z + 0.3 * z * z + 0.1 * z * np.sqrt(z) * g * g
    return (mm * dt(1e-3)).astype(dt, copy=False)


def rounded_gaussian_lut(sigma: float, dtype=np.int32) -> NDArray[np.signedinteger]:
    """(256,) table: byte ``b`` -> ``round(sigma * Phi^-1((b + 0.5) / 256))``.

    Indexing it with uniform random bytes draws rounded N(0, sigma^2) samples at a fraction of
    the cost of ``standard_normal`` (the distribution is resolved in steps of 1/256; the
    variance is within 1 % of sigma^2 + 1/12 for sigma >= 0.5).
    """
    from scipy.special import ndtri

    q = ndtri((np.arange(256) + 0.5) / 256.0)
    return np.rint(sigma * q).astype(dtype)


def incidence_angle(depth_m: NDArray[np.floating], K: NDArray[np.float64]) -> NDArray[np.float32]:
    """Incidence angle [rad] per pixel, from the normals of a depth image (H, W).

    With ``P(u, v) = z r``, ``r = (xb, yb, 1)``, ``xb = (u - cx)/fx``, ``yb = (v - cy)/fy``, the
    tangents are ``dP/du = z_u r + (z/fx) e_x`` and ``dP/dv = z_v r + (z/fy) e_y``; their cross
    product, scaled by ``fx fy / z``, is ``n = (-g_u, -g_v, g_u xb + g_v yb + z)`` with
    ``g_u = fx z_u``, ``g_v = fy z_v``, and ``n . r = z``, so

        cos theta = z / (|n| |r|).

    Derivatives are central differences where the two one-sided ones agree (within half the
    smaller plus 1 mm/px), else the one-sided difference of smaller magnitude, so a depth edge
    does not tilt the surfaces beside it. Invalid pixels (z <= 0) get ``pi/2``.
    """
    K = check_K(K)
    z = np.asarray(depth_m, dtype=np.float32)
    if z.ndim != 2:
        raise InputError(f"depth must have shape (H, W), got {z.shape}")
    H, W = z.shape
    xb, yb, r2 = _ray_tables(K.tobytes(), H, W)
    gu = _grad(z, 1)
    gu *= np.float32(K[0, 0])
    gv = _grad(z, 0)
    gv *= np.float32(K[1, 1])
    nz = gu * xb
    nz += gv * yb
    nz += z
    norm = gu * gu  # |n|^2 |r|^2, then its root, in place
    norm += gv * gv
    norm += nz * nz
    norm *= r2
    np.sqrt(norm, out=norm)
    cos = np.zeros_like(z)
    np.divide(z, norm, out=cos, where=(z > 0) & (norm > 0))
    np.clip(cos, 0, 1, out=cos)
    return np.arccos(cos, out=cos)


@functools.lru_cache(maxsize=8)
def _ray_tables(K_bytes: bytes, H: int, W: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``xb`` (1, W), ``yb`` (H, 1) and ``|r|^2 = xb^2 + yb^2 + 1`` (H, W), float32, of the
    rays ``r = K^-1 (u, v, 1)`` (zero skew), for one camera (``K.tobytes()``) and image size."""
    K = np.frombuffer(K_bytes, dtype=np.float64).reshape(3, 3)
    xb = ((np.arange(W) - K[0, 2]) / K[0, 0]).astype(np.float32)[None, :]
    yb = ((np.arange(H) - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None]
    r2 = xb * xb + yb * yb + 1
    for a in (xb, yb, r2):
        a.flags.writeable = False
    return xb, yb, r2


def _grad(z: NDArray[np.float32], axis: int) -> NDArray[np.float32]:
    """Per-pixel dz along ``axis`` [m/px] (see :func:`incidence_angle`).

    An invalid neighbour (z = 0, while valid depths are >= near) differs by metres, so it is
    never the smaller one-sided difference; only isolated pixels get a meaningless slope.
    The one-sided differences are views into one padded difference array ``D`` (forward
    ``D[1:]``, backward ``D[:-1]``; the border repeats its neighbour), so no copy is made.
    """
    zz = z if axis == 1 else z.T
    H, W = zz.shape
    D = np.empty((H, W + 1), np.float32)
    np.subtract(zz[:, 1:], zz[:, :-1], out=D[:, 1:-1])
    D[:, 0] = D[:, 1]
    D[:, -1] = D[:, -2]
    fwd, bwd = D[:, 1:], D[:, :-1]
    aD = np.abs(D)
    af, ab = aD[:, 1:], aD[:, :-1]
    g = np.where(af <= ab, fwd, bwd)
    tol = np.minimum(af, ab)  # smooth where |fwd - bwd| <= tol / 2 + 1 mm/px
    tol *= np.float32(0.5)
    tol += np.float32(1e-3)
    jump = np.subtract(fwd, bwd)
    np.abs(jump, out=jump)
    central = np.add(fwd, bwd)
    central *= np.float32(0.5)
    np.copyto(g, central, where=jump <= tol)  # central away from edges
    return g if axis == 1 else g.T


def apply_kinect_noise(
    depth_m: NDArray[np.floating],
    K: NDArray[np.float64],
    cfg: NoiseConfig,
    rng: np.random.Generator,
    incidence: NDArray[np.float64] | None = None,
) -> F32:
    """Kinect v2 noise on a clean depth image (module docstring for the model).

    Args:
        depth_m: (H, W) clean depth [m], 0 = nothing hit.
        K: (3, 3) intrinsics (for the normals).
        cfg: the noise parts and their parameters.
        rng: the frame's generator; the same generator state gives the same noise.
        incidence: optional (H, W) incidence angles [rad]; computed from ``depth_m`` if None.

    Returns:
        (H, W) float32 noisy depth [m], 0 = invalid. Returns a copy even with noise off.
    """
    z = np.array(depth_m, dtype=np.float32)
    if z.ndim != 2:
        raise InputError(f"depth must have shape (H, W), got {z.shape}")
    if not cfg.enabled:
        return z
    theta = incidence_angle(z, K) if incidence is None else np.asarray(incidence, np.float32)
    if theta.shape != z.shape:
        raise InputError(f"incidence shape {theta.shape} differs from depth shape {z.shape}")
    H, W = z.shape
    if cfg.lateral.enabled and cfg.lateral.sigma_px > 0:
        z, theta = _lateral(z, theta, cfg.lateral.sigma_px, rng)
    if cfg.flying_pixels.enabled and cfg.flying_pixels.prob > 0:
        z = _flying_pixels(z, cfg.flying_pixels.edge_threshold_m, cfg.flying_pixels.prob, rng)
    valid = z > 0
    if cfg.axial.enabled and cfg.axial.scale > 0:
        sigma = axial_sigma(z, theta) * np.float32(cfg.axial.scale)
        z = np.where(valid, z + rng.standard_normal((H, W), dtype=np.float32) * sigma, 0)
    if cfg.dropout.enabled:
        d = cfg.dropout
        drop = (z < d.min_range_m) | (z > d.max_range_m)
        drop |= theta > np.deg2rad(d.max_incidence_deg)
        if d.random_prob > 0:
            drop |= rng.random((H, W), dtype=np.float32) < d.random_prob
        z = np.where(drop, 0, z)
    if cfg.quantization.enabled:
        step = np.float32(cfg.quantization.step_m)
        z = np.rint(z / step) * step  # float32 counts steps exactly below 2^24 steps
    z[~(z > 0)] = 0
    return z.astype(np.float32, copy=False)


def _lateral(
    z: NDArray[np.float32], theta: NDArray[np.float32], sigma: float, rng: np.random.Generator
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Each pixel reads (z, theta) of the pixel displaced by rounded N(0, sigma^2) in u and v
    (edges replicated beyond the border). One random uint16 per pixel: its high byte draws
    du, its low byte dv, through :func:`rounded_gaussian_lut`."""
    H, W = z.shape
    offsets, base, pad = _lateral_tables(float(sigma), H, W)
    src = base + offsets.take(rng.integers(0, 65536, (H, W), dtype=np.uint16))  # (H, W)
    zp = np.pad(z, pad, mode="edge").ravel()
    tp = np.pad(theta, pad, mode="edge").ravel()
    return zp.take(src), tp.take(src)


@functools.lru_cache(maxsize=8)
def _lateral_tables(sigma: float, H: int, W: int) -> tuple[np.ndarray, np.ndarray, int]:
    """(65536,) flat offsets ``dv * Wp + du`` per uint16, (H, W) flat index of each pixel in
    the padded image, and the pad width."""
    lut = rounded_gaussian_lut(sigma)
    pad = int(np.abs(lut).max())
    Wp = W + 2 * pad
    b = np.arange(65536)
    offsets = (lut[b & 255] * Wp + lut[b >> 8]).astype(np.intp)
    v, u = np.mgrid[0:H, 0:W]
    base = ((v + pad) * Wp + (u + pad)).astype(np.intp)
    offsets.flags.writeable = False
    base.flags.writeable = False
    return offsets, base, pad


def _flying_pixels(
    z: NDArray[np.float32], threshold: float, prob: float, rng: np.random.Generator
) -> NDArray[np.float32]:
    """Mix edge pixels with the depth of their most different valid 4-neighbour.

    The largest gap to a valid 4-neighbour comes from the horizontal and vertical differences;
    the neighbour itself is looked up only at the (few) edge pixels.
    """
    H, W = z.shape
    dh = np.abs(z[:, 1:] - z[:, :-1])  # (H, W-1): gap between (v, u) and (v, u+1)
    dh *= np.minimum(z[:, 1:], z[:, :-1]) > 0  # 0 unless both valid
    dv = np.abs(z[1:] - z[:-1])  # (H-1, W)
    dv *= np.minimum(z[1:], z[:-1]) > 0
    gap = np.zeros_like(z)
    gap[:, :-1] = dh
    np.maximum(gap[:, 1:], dh, out=gap[:, 1:])
    np.maximum(gap[:-1], dv, out=gap[:-1])
    np.maximum(gap[1:], dv, out=gap[1:])
    cand = np.flatnonzero(gap > threshold)  # the few edge pixels: draw only for them
    idx = cand[rng.random(cand.size, dtype=np.float32) < prob]
    t = rng.random(idx.size, dtype=np.float32)
    v, u = np.divmod(idx, W)
    # gaps to the right, left, below and above neighbours at the edge pixels, (4, n)
    g4 = np.zeros((4, len(v)), np.float32)
    r, l, b, a = u < W - 1, u > 0, v < H - 1, v > 0
    g4[0, r] = dh[v[r], u[r]]
    g4[1, l] = dh[v[l], u[l] - 1]
    g4[2, b] = dv[v[b], u[b]]
    g4[3, a] = dv[v[a] - 1, u[a]]
    which = g4.argmax(axis=0)
    nv = v + np.array([0, 0, 1, -1])[which]
    nu = u + np.array([1, -1, 0, 0])[which]
    out = z.copy()
    out[v, u] = z[v, u] + t * (z[nv, nu] - z[v, u])
    return out
