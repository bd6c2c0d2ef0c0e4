"""Procedural surface textures for the table and the floor (domain randomisation).

A fixed bank, made from a fixed seed, is written once as PNG files to the cache folder, so
every worker process loads the very same textures. Index 0 is plain white: pybullet cannot
take a texture off a shape again, so "untextured" means "white texture" tinted by the shape's
colour.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from vlink.data.mesh import sphere_mesh_file
from vlink.io import write_bytes

#: Bumped when the generator changes; part of the file names.
TEXTURE_VERSION = 1
N_TEXTURES = 12
SIZE = 256


def _make(kind: int, rng: np.random.Generator) -> np.ndarray:
    """(SIZE, SIZE, 3) uint8 texture of a given kind (0 plain, 1 checker, 2 stripes, 3 noise)."""
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    if kind == 0:
        return np.full((SIZE, SIZE, 3), 255, np.uint8)
    a = rng.uniform(0.45, 1.0, 3)
    b = rng.uniform(0.2, 1.0, 3)
    if kind == 1:
        period = int(rng.integers(8, 64))
        t = (((xx // period) + (yy // period)) % 2)[..., None]
    elif kind == 2:
        period = rng.uniform(6, 40)
        ang = rng.uniform(0, np.pi)
        t = (0.5 + 0.5 * np.sin((xx * np.cos(ang) + yy * np.sin(ang)) * 2 * np.pi / period))[
            ..., None
        ]
    else:
        small = rng.uniform(0, 1, (int(rng.integers(4, 32)),) * 2).astype(np.float32)
        t = cv2.resize(small, (SIZE, SIZE), interpolation=cv2.INTER_CUBIC)[..., None]
        t = t + rng.normal(0, 0.08, (SIZE, SIZE, 1))
    img = np.clip(a * t + b * (1 - t), 0, 1)
    return np.rint(img * 255).astype(np.uint8)


def texture_files(cache_dir: str | os.PathLike[str] | None = None) -> list[Path]:
    """The texture bank's PNG paths (written on first use), index 0 plain white."""
    folder = sphere_mesh_file(2, cache_dir).parent.parent / "textures"
    paths = [folder / f"tex-v{TEXTURE_VERSION}-{i:02d}.png" for i in range(N_TEXTURES)]
    if all(p.is_file() for p in paths):
        return paths
    rng = np.random.default_rng([TEXTURE_VERSION, 20240611])
    for i, path in enumerate(paths):
        img = _make(0 if i == 0 else 1 + (i - 1) % 3, rng)
        if not path.is_file():
            ok, buf = cv2.imencode(".png", img[..., ::-1])
            if not ok:
                raise RuntimeError("PNG encoding of a texture failed")
            write_bytes(path, buf.tobytes())
    return paths
