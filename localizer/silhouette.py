"""The box as a measurement of the ball's silhouette: edges of a sphere's image, and which
edges of a box are silhouette edges.

A plane through the camera centre ``x - u' z = 0`` (``u' = (u - cx)/fx``) is tangent to the
sphere ``(c, r)`` when ``|c_x - u' c_z| = r sqrt(1 + u'²)``, i.e.

    (c_z² - r²) u'² - 2 c_x c_z u' + (c_x² - r²) = 0,
    u'± = (c_x c_z ± r sqrt(c_x² + c_z² - r²)) / (c_z² - r²),

the left and right edges of the sphere's image (the same in y for the top and bottom). The
tight box of the pixels whose centres fall inside has edges ``ceil(u_L)`` and
``floor(u_R) + 1`` in edge coordinates (``vlink.geometry``), which are, on average, the
silhouette's edges ``u_L + ½`` and ``u_R + ½`` with a uniform ±½ px error (σ ≈ 0.29 px).

The box constrains the radius where the depth does not: on a small or far cap, the depth
pins the front surface but trades the radius against the centre's depth; the silhouette's
width gives ``r/z``. An edge is a silhouette edge only where the ball ends there: not at the
image border, not against a nearer occluder, not cut through the ball (a too-tight box) and
not out in the background (a too-loose one); :func:`silhouette_edges` tests each edge
against the depth just inside and just outside it. The refinement takes the used edges and
their analytic derivatives in ``(c, r)`` from :func:`edge_pair`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np


def sphere_box_edges(c: np.ndarray, r: float | np.ndarray, K: np.ndarray) -> np.ndarray:
    """Edge-coordinate box ``(x1, y1, x2, y2)`` of the sphere's silhouette (no skew).

    ``c`` (3,) or (M, 3) and ``r`` scalar or (M,) give (4,) or (M, 4). NaN where the camera
    is within the sphere's depth (``c_z <= r``).
    """
    C = np.atleast_2d(np.asarray(c, dtype=np.float64))
    R = np.broadcast_to(np.asarray(r, dtype=np.float64), (len(C),))
    cz, r2 = C[:, 2], R * R
    den = cz * cz - r2
    with np.errstate(invalid="ignore", divide="ignore"):
        ca = C[:, :2]  # (M, 2): x and y
        root = R[:, None] * np.sqrt(np.maximum(ca * ca + (cz * cz - r2)[:, None], 0.0))
        lo = (ca * cz[:, None] - root) / den[:, None]
        hi = (ca * cz[:, None] + root) / den[:, None]
    f = np.array([K[0, 0], K[1, 1]])
    pp = np.array([K[0, 2], K[1, 2]]) + 0.5
    out = np.concatenate([f * lo + pp, f * hi + pp], axis=1)  # (M, 4)
    out[den <= 0] = np.nan
    return out[0] if np.ndim(c) == 1 else out


def edge_pair(
    a: float, cz: float, r: float, f: float, p: float
) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
    """The two silhouette edges along one image axis of one sphere, with their derivatives.

    ``a`` is ``c_x`` (left and right edges) or ``c_y`` (top and bottom), ``f`` and ``p`` that
    axis's focal length and principal point + ½ [px]. With ``D = c_z² - r²`` and
    ``S = sqrt(a² + D)``, the edges are ``f u'± + p``, ``u'± = (a c_z ± r S) / D`` (module
    docstring), computed with the same IEEE operations as :func:`sphere_box_edges`, and

        ∂u'±/∂a   = (c_z ± r a / S) / D,
        ∂u'±/∂c_z = (a ± r c_z / S - 2 c_z u'±) / D,
        ∂u'±/∂r   = (±(S - r² / S) + 2 r u'±) / D.

    Returns ``(edge, ∂edge/∂a, ∂edge/∂c_z, ∂edge/∂r)`` [px, px/m] for the lower edge, then
    the upper one; NaN where ``c_z <= r``. Python floats: a refinement step needs one sphere,
    for which numpy's per-call cost would dominate.
    """
    den = cz * cz - r * r
    if not den > 0:
        nan4 = (math.nan,) * 4
        return nan4, nan4
    S = math.sqrt(max(a * a + den, 0.0))
    root = r * S
    u_lo, u_hi = (a * cz - root) / den, (a * cz + root) / den
    ra, rz, rr = r * a / S, r * cz / S, S - r * r / S  # the ± terms of the derivatives
    lo = (f * u_lo + p, f * ((cz - ra) / den), f * ((a - rz - 2.0 * cz * u_lo) / den))
    hi = (f * u_hi + p, f * ((cz + ra) / den), f * ((a + rz - 2.0 * cz * u_hi) / den))
    return (*lo, f * ((2.0 * r * u_lo - rr) / den)), (*hi, f * ((rr + 2.0 * r * u_hi) / den))


@dataclass(frozen=True)
class SilhouettePrior:
    """Box edges used as measurements of the silhouette: ``(edge - model) / sigma_px``."""

    box_xyxy: np.ndarray  # (4,) edge coordinates [px]
    use: np.ndarray  # (4,) bool, which edges are silhouette edges
    K: np.ndarray  # (3, 3)
    sigma_px: float

    def residuals(self, c: np.ndarray, r: float) -> np.ndarray:
        """(k,) normalised residuals ``(edge - model)/σ`` of the used edges."""
        e = (self.box_xyxy - sphere_box_edges(c, r, self.K))[self.use] / self.sigma_px
        return np.where(np.isfinite(e), e, 1e3)

    def jacobian(self, c: np.ndarray, r: float, free_r: bool, h: float = 1e-7) -> np.ndarray:
        """(k, 4 or 3) forward-difference Jacobian of :meth:`residuals` in (c, r).

        The reference for the analytic one of :meth:`residuals_and_jacobian`.
        """
        k = 4 if free_r else 3
        X = np.tile(np.r_[c, r], (k + 1, 1))  # (k+1, 4): base, then one step per parameter
        X[np.arange(1, k + 1), np.arange(k)] += h
        E = (self.box_xyxy - sphere_box_edges(X[:, :3], X[:, 3], self.K))[:, self.use]
        E = np.where(np.isfinite(E), E, 1e3) / self.sigma_px
        return (E[1:] - E[0]).T / h

    @cached_property
    def _scalars(self) -> tuple[list[tuple[int, float]], tuple[float, float, float, float]]:
        """``(index, box value [px])`` of the used edges, and ``(fx, fy, cx + ½, cy + ½)``."""
        K = self.K
        fp = (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]) + 0.5, float(K[1, 2]) + 0.5)
        return [(int(i), float(self.box_xyxy[i])) for i in np.flatnonzero(self.use)], fp

    @cached_property
    def _axes(self) -> tuple[bool, bool]:
        """Whether any x edge (x1, x2) and any y edge (y1, y2) is used."""
        return bool(self.use[0] or self.use[2]), bool(self.use[1] or self.use[3])

    def residuals_and_jacobian(
        self, c: np.ndarray, r: float, free_r: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`residuals` (k,) and their analytic Jacobian (k, 4 or 3) in (c, r).

        ``∂res/∂θ = -(∂edge/∂θ) / σ`` from :func:`edge_pair`; rows of non-finite residuals
        (the 1e3 stand-ins) have a zero Jacobian. The residuals are the same numbers as
        :meth:`residuals`; the Jacobian agrees with :meth:`jacobian` to its finite-difference
        error.
        """
        used, (fx, fy, px, py) = self._scalars
        cz, rr = float(c[2]), float(r)
        xe = edge_pair(float(c[0]), cz, rr, fx, px) if self._axes[0] else None
        ye = edge_pair(float(c[1]), cz, rr, fy, py) if self._axes[1] else None
        k = 4 if free_r else 3
        sig = self.sigma_px
        res, jac = [], []
        for i, b in used:  # i: 0 x1, 1 y1, 2 x2, 3 y2
            e, d_a, d_z, d_r = (xe if i % 2 == 0 else ye)[i // 2]  # type: ignore[index]
            v = (b - e) / sig
            if math.isfinite(v):
                row = [-d_a / sig, 0.0] if i % 2 == 0 else [0.0, -d_a / sig]
                row += [-d_z / sig, -d_r / sig]
            else:
                v, row = 1e3, [0.0, 0.0, 0.0, 0.0]
            res.append(v)
            jac.append(row[:k])
        return np.array(res), np.array(jac).reshape(len(used), k)


def silhouette_edges(
    depth: np.ndarray,
    box: np.ndarray,
    c: np.ndarray,
    r: float,
    strip_px: int = 3,
    min_background: float = 0.7,
) -> np.ndarray:
    """(4,) bool: which edges of ``box`` (x1, y1, x2, y2) are edges of the ball at ``(c, r)``.

    An edge counts when it is at least one pixel inside the image, at least
    ``min_background`` of the ``strip_px`` pixels just outside it are background (farther
    than ``c_z + r``, or no return), and the 2 pixels just inside it hold ball depth
    (within r of ``c_z``).
    """
    H, W = depth.shape
    x1, y1, x2, y2 = (round(float(b)) for b in box)
    use = np.zeros(4, dtype=bool)
    if x2 - x1 < 2 or y2 - y1 < 2:
        return use
    strips = [  # (outside, inside) index windows of each edge
        ((slice(y1, y2), slice(max(x1 - strip_px, 0), x1)), (slice(y1, y2), slice(x1, x1 + 2))),
        ((slice(max(y1 - strip_px, 0), y1), slice(x1, x2)), (slice(y1, y1 + 2), slice(x1, x2))),
        ((slice(y1, y2), slice(x2, x2 + strip_px)), (slice(y1, y2), slice(x2 - 2, x2))),
        ((slice(y2, y2 + strip_px), slice(x1, x2)), (slice(y2 - 2, y2), slice(x1, x2))),
    ]
    inside_image = [x1 >= 1, y1 >= 1, x2 <= W - 1, y2 <= H - 1]
    # float64 scalars: float32 depth is compared in float64, as if converted first
    zc, rr = np.float64(c[2]), np.float64(r)
    zfar = zc + rr
    for k, ((ov, ou), (iv, iu)) in enumerate(strips):
        if not inside_image[k]:
            continue
        out, ins = depth[ov, ou], depth[iv, iu]
        if out.size == 0 or ins.size == 0:
            continue
        # background: no return (0, NaN) or farther than the ball's back
        background = out.size - np.count_nonzero((out > 0) & (out <= zfar))
        if background / out.size >= min_background:
            use[k] = np.count_nonzero((ins > 0) & (np.abs(ins - zc) < rr)) >= 2
    return use
