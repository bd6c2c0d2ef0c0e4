"""Fine sphere meshes for ball visuals.

pybullet's built-in sphere visual is a coarse polygon: rendered and fitted from depth at
1.5 m, an 8 cm ball comes out 3.4 mm too small. vlink draws balls with an icosphere
instead: the 20 faces of an icosahedron, each split into 4 ``subdivisions`` times
(``20 * 4**s`` faces), vertices pushed onto the unit sphere.

A flat face lies inside the sphere by up to its sagitta ``1 - cos(a)`` (``a`` the angle from
the face's centre to its corners), so the mesh is scaled by ``1 / mean|p|`` over its surface:
its area-weighted mean radius is then exactly 1 and a least-squares sphere fit to its surface
returns the nominal radius. Vertices then sit 0.29 % (s = 3), 0.07 % (s = 4) or 0.02 % (s = 5)
of the radius outside the sphere and face centres about as far inside; measured from rendered,
noise-free depth, an 8 cm ball at 1.5 m fits to 0.004 mm (s = 3, 1280 faces), 0.002 mm (s = 4)
and 0.001 mm (s = 5), against 3.4 mm for pybullet's sphere (benchmarks/bench_synth.py).

>>> v, f = icosphere(2)
>>> v.shape, f.shape
((162, 3), (320, 3))
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vlink.errors import InputError
from vlink.io import write_text

#: Bumped when the mesh or its file format changes (it is part of the cache file name).
MESH_VERSION = 1


def icosphere(subdivisions: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Unit icosphere, area-mean radius 1.

    Args:
        subdivisions: times each triangle is split in 4 (0..7).

    Returns:
        ``(vertices (V, 3), faces (F, 3))``, faces counter-clockwise seen from outside,
        ``V = 10 * 4**s + 2``, ``F = 20 * 4**s``.
    """
    if not 0 <= int(subdivisions) <= 7:
        raise InputError(f"subdivisions must be in 0..7, got {subdivisions}")
    t = (1.0 + 5.0**0.5) / 2.0
    verts = [
        (-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0),
        (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
        (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1),
    ]  # fmt: skip
    faces = [
        (0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11),
        (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8),
        (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9),
        (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1),
    ]  # fmt: skip
    v = np.array(verts, dtype=np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    f = np.array(faces, dtype=np.int64)
    for _ in range(int(subdivisions)):
        v, f = _subdivide(v, f)
    v /= _mean_surface_radius(v, f)
    return v, f


def _subdivide(
    v: NDArray[np.float64], f: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Split each triangle into 4 at its edge midpoints (shared edges share one vertex)."""
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])  # (3F, 2)
    key = np.sort(edges, axis=1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    mid = v[uniq[:, 0]] + v[uniq[:, 1]]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    nf = len(f)
    m01, m12, m20 = (len(v) + inv.reshape(3, nf)).astype(np.int64)
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    new_f = np.concatenate(
        [
            np.stack([a, m01, m20], 1),
            np.stack([b, m12, m01], 1),
            np.stack([c, m20, m12], 1),
            np.stack([m01, m12, m20], 1),
        ]
    )
    return np.concatenate([v, mid]), new_f


def _mean_surface_radius(v: NDArray[np.float64], f: NDArray[np.int64]) -> float:
    """Area-weighted mean of |p| over the triangles' surface (7-point barycentric rule)."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)  # (F,)
    bary = np.array(
        [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5],
         [1 / 3, 1 / 3, 1 / 3]]
    )  # fmt: skip
    w = np.array([3, 3, 3, 8, 8, 8, 27], dtype=np.float64) / 60.0
    pts = bary[:, 0, None, None] * a + bary[:, 1, None, None] * b + bary[:, 2, None, None] * c
    r = np.linalg.norm(pts, axis=2)  # (7, F)
    return float((w @ r) @ area / area.sum())


def obj_text(v: NDArray[np.float64], f: NDArray[np.int64]) -> str:
    """Wavefront OBJ text with per-vertex normals (smooth shading); deterministic bytes."""
    n = v / np.linalg.norm(v, axis=1, keepdims=True)
    lines = ["# vlink icosphere, unit area-mean radius"]
    lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in v]
    lines += [f"vn {x:.9f} {y:.9f} {z:.9f}" for x, y, z in n]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in f + 1]
    return "\n".join(lines) + "\n"


def sphere_mesh_file(
    subdivisions: int = 5, cache_dir: str | os.PathLike[str] | None = None
) -> Path:
    """Path of the unit icosphere OBJ, written once (atomically) into ``cache_dir``.

    The default cache is ``$VLINK_CACHE/meshes`` or ``<tmp>/vlink-cache-<uid>/meshes``. The file
    name carries the subdivision level and :data:`MESH_VERSION`, so a stale file is never used.
    """
    if cache_dir is None:
        root = os.environ.get("VLINK_CACHE") or os.path.join(
            tempfile.gettempdir(), f"vlink-cache-{os.getuid()}"
        )
        cache_dir = os.path.join(root, "meshes")
    path = Path(cache_dir) / f"icosphere-s{int(subdivisions)}-v{MESH_VERSION}.obj"
    if not path.is_file():
        write_text(path, obj_text(*icosphere(subdivisions)))
    return path


def ball_mesh_file(
    radius: float, subdivisions: int = 5, cache_dir: str | os.PathLike[str] | None = None
) -> Path:
    """A file name for the unit icosphere that is unique to ``radius`` (to the micrometre).

    pybullet's EGL renderer caches a mesh by its file name and applies ``meshScale`` only on the
    first load, so two balls of different radii drawn from one file come out the same size.
    Each radius therefore gets its own name: a symbolic link to the unit mesh (no copy), to be
    loaded with ``meshScale = [radius] * 3``. Quantise radii (``balls.radius_step``) to keep
    the renderer's cache small: each distinct radius holds one copy of the mesh in memory.
    """
    if not radius > 0:
        raise InputError(f"radius must be positive, got {radius}")
    unit = sphere_mesh_file(subdivisions, cache_dir)
    link = unit.with_name(f"{unit.stem}-r{round(radius * 1e6):07d}um.obj")
    if not link.exists():
        tmp = link.with_name(f".tmp-{os.getpid()}-{link.name}")
        try:
            os.symlink(unit.name, tmp)
            os.replace(tmp, link)
        except OSError:
            if tmp.is_symlink():
                tmp.unlink()
            if not link.exists():
                raise
    return link
