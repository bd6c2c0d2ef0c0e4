"""Capsules that enclose the arm's collision meshes: the geometry whole-arm protection uses.

Every collision mesh of the URDF (Pinocchio's ``GeometryModel``, read with coal's loader
for the mesh paths and placements) is wrapped in the smallest capsule found for it: a
segment [a, b] and a radius r such that every vertex v of the mesh lies within r of the
segment. Capsules enclose the mesh's vertices, hence their convex hull, hence the mesh
(pybullet's collision shape for a URDF mesh is that hull), so a capsule clear of a ball
means the link is clear of it; ``tests/test_controller_capsules.py`` checks the enclosure
vertex by vertex and against pybullet's distances.

Fit (per mesh, vertices V in the parent joint's frame): for an axis direction û through a
point o, the radius is the largest distance of a vertex from the axis line,
r = max_v ρ_v, and the segment is the shortest one whose caps still hold every vertex,
t_b = max_v (t_v − √(r² − ρ_v²)), t_a = min_v (t_v + √(r² − ρ_v²)) (t_v the vertex's
coordinate along û). The axis starts on the principal component and Nelder-Mead moves
(û, o) to minimise the capsule's volume πr²L + 4/3 πr³; the fit is deterministic.

pybullet's shape for a URDF mesh is its hull grown by Bullet's collision margin (measured at up
to 0.98 mm outside the vertices' capsule), so each mesh capsule's radius gets
:data:`HULL_MARGIN_M` more: the controller's geometry then encloses what the simulation's
collision check sees.

The tool is one more capsule on the flange link: radius ``tool_radius`` from the flange
face to the tool point (the shape :mod:`vlink.study.sim` gives pybullet).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.optimize import minimize

F64 = NDArray[np.float64]

#: Added to each mesh capsule's radius [m]: Bullet's collision margin round a mesh's hull.
HULL_MARGIN_M = 0.002


@dataclass(frozen=True)
class LinkCapsule:
    """A capsule fixed to joint ``joint`` of the Pinocchio model.

    ``a``, ``b``: (3,) segment ends in that joint's frame [m]; ``radius`` [m]; ``name``: the
    link it wraps (``vlink_tool`` for the tool).
    """

    name: str
    joint: int
    a: F64
    b: F64
    radius: float


def read_stl(path: str | Path) -> F64:
    """The vertices (3n, 3) [file units] of a binary or ASCII STL file."""
    raw = Path(path).read_bytes()
    if raw[:5] == b"solid" and b"facet" in raw[:512]:
        rows = [ln.split()[1:4] for ln in raw.decode("ascii", "replace").splitlines()
                if ln.strip().startswith("vertex")]  # fmt: skip
        return np.asarray(rows, dtype=np.float64)
    n = int(np.frombuffer(raw, dtype="<u4", count=1, offset=80)[0])
    rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    tri = np.frombuffer(raw, dtype=rec, count=n, offset=84)
    return tri["v"].reshape(-1, 3).astype(np.float64)


def _capsule_for_axis(V: F64, u: F64, o: F64) -> tuple[F64, F64, float]:
    """The tightest capsule on the axis line (o, û) holding every row of ``V`` (module doc)."""
    rel = V - o
    t = rel @ u
    rho2 = np.maximum(np.einsum("ij,ij->i", rel, rel) - t * t, 0.0)
    r = float(np.sqrt(rho2.max()))
    cap = np.sqrt(np.maximum(r * r - rho2, 0.0))
    tb, ta = float(np.max(t - cap)), float(np.min(t + cap))
    if ta > tb:  # a sphere holds them all: a degenerate capsule
        ta = tb = 0.5 * (ta + tb)
    return o + ta * u, o + tb * u, r


def fit_capsule(V: F64) -> tuple[F64, F64, float]:
    """``(a (3,), b (3,), r)``: a small capsule enclosing every point of ``V`` (n, 3)."""
    V = np.unique(np.asarray(V, dtype=np.float64), axis=0)
    c = V.mean(axis=0)
    _, _, Vt = np.linalg.svd(V - c, full_matrices=False)
    u0, e1, e2 = Vt[0], Vt[1], Vt[2]

    def params(x: F64) -> tuple[F64, F64]:
        u = u0 + x[0] * e1 + x[1] * e2
        return u / np.linalg.norm(u), c + x[2] * e1 + x[3] * e2

    def volume(x: F64) -> float:
        a, b, r = _capsule_for_axis(V, *params(x))
        return float(np.pi * r * r * np.linalg.norm(b - a) + 4.0 / 3.0 * np.pi * r**3)

    best = minimize(volume, np.zeros(4), method="Nelder-Mead",
                    options={"xatol": 1e-6, "fatol": 1e-12, "maxiter": 4000})  # fmt: skip
    x = best.x if best.fun < volume(np.zeros(4)) else np.zeros(4)
    a, b, r = _capsule_for_axis(V, *params(x))
    # the fit's float error must not leave a vertex outside: widen by what the check finds
    return a, b, r + max(capsule_excess(V, a, b, r), 0.0) + 1e-9


def capsule_excess(V: F64, a: F64, b: F64, r: float) -> float:
    """max_v (dist(v, [a, b]) − r) [m]: ≤ 0 exactly when the capsule holds every point."""
    ab = b - a
    L2 = float(ab @ ab)
    t = np.clip(((V - a) @ ab) / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(V))
    return float(np.max(np.linalg.norm(V - (a + t[:, None] * ab), axis=1)) - r)


@functools.lru_cache(maxsize=8)
def _mesh_capsules(urdf: str) -> tuple[LinkCapsule, ...]:
    model = pin.buildModelFromUrdf(urdf)
    geom = pin.buildGeomFromUrdf(model, urdf, pin.COLLISION, package_dirs=[str(Path(urdf).parent)])
    out = []
    for obj in geom.geometryObjects:
        V = read_stl(obj.meshPath) * np.asarray(obj.meshScale)
        M = obj.placement  # the mesh's frame in its parent joint's frame
        V = V @ M.rotation.T + M.translation
        a, b, r = fit_capsule(V)
        link = model.frames[obj.parentFrame].name
        out.append(LinkCapsule(link, int(obj.parentJoint), a, b, float(r) + HULL_MARGIN_M))
    return tuple(out)


def arm_capsules(
    urdf: str | Path, flange_joint: int, flange_face: F64, tool_point: F64, tool_radius: float
) -> tuple[LinkCapsule, ...]:
    """The mesh capsules of ``urdf`` (cached per file) plus the tool's capsule, from the
    flange face to the tool point (both (3,) in the flange joint's frame [m])."""
    tool = LinkCapsule("vlink_tool", int(flange_joint), np.asarray(flange_face, np.float64),
                       np.asarray(tool_point, dtype=np.float64), float(tool_radius))  # fmt: skip
    return (*_mesh_capsules(str(urdf)), tool)
