"""A toy COCO split of drawn, shaded discs in vlink's dataset format (for smoke tests and
for trying the training pipeline without running ``vlink synth``), and the shipped training
config shrunk to train on it in seconds (:func:`smoke_config`).

Every field ``vlink.data.dataset.DatasetSplit`` reads is written (depth is a flat plane with
the discs as hemispheres in front of it, K a pinhole of the given size). Frame ``i`` with
``i % empty_every == empty_every - 1`` has no balls (a background-only image).
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from vlink.data.dataset import write_depth_png, write_rgb_png
from vlink.data.workspace import BALL_COLORS
from vlink.io import write_json


def write_toy_split(
    root: str | os.PathLike[str],
    n_images: int,
    rng: np.random.Generator,
    size: tuple[int, int] = (256, 212),
    classes: dict[str, tuple[float, float, float]] | None = None,
    max_balls: int = 3,
    empty_every: int = 5,
    crowd_every: int = 7,
) -> Path:
    """Write ``n_images`` frames of size (W, H) under ``root``; return ``root``."""
    root = Path(root)
    classes = classes or BALL_COLORS
    names = list(classes)
    w, h = size
    K = [[0.7 * w, 0.0, (w - 1) / 2], [0.0, 0.7 * w, (h - 1) / 2], [0.0, 0.0, 1.0]]
    images, anns = [], []
    yy, xx = np.mgrid[0:h, 0:w]
    for i in range(n_images):
        base = rng.integers(60, 200, size=3)
        rgb = np.clip(base + rng.normal(0, 8, (h, w, 3)), 0, 255)
        depth = np.full((h, w), 1.5, np.float32)
        n = 0 if i % empty_every == empty_every - 1 else int(rng.integers(1, max_balls + 1))
        placed: list[tuple[float, float, float]] = []
        for _ in range(n):
            for _try in range(20):
                r = float(rng.uniform(6, 22))
                cx, cy = float(rng.uniform(r, w - r)), float(rng.uniform(r, h - r))
                if all(np.hypot(cx - a, cy - b) > r + c + 2 for a, b, c in placed):
                    break
            else:
                continue
            placed.append((cx, cy, r))
            k = int(rng.integers(len(names)))
            col = np.array(classes[names[k]]) * 255
            d2 = ((xx + 0.5 - cx) ** 2 + (yy + 0.5 - cy) ** 2) / r**2
            m = d2 <= 1.0
            shade = 0.55 + 0.45 * np.sqrt(np.clip(1 - d2, 0, 1))
            rgb[m] = (col[None] * shade[m][:, None]).clip(0, 255)
            depth[m] = 1.5 - 0.05 * np.sqrt(np.clip(1 - d2[m], 0, 1))
            vs, us = np.nonzero(m)
            x1, y1, x2, y2 = us.min(), vs.min(), us.max() + 1, vs.max() + 1
            z = 1.45
            c_cam = [(cx - 0.5 - K[0][2]) * z / K[0][0], (cy - 0.5 - K[1][2]) * z / K[1][1], z]
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": i + 1,
                    "category_id": k + 1,
                    "bbox": [float(x1), float(y1), float(x2 - x1), float(y2 - y1)],
                    "area": float(m.sum()),
                    "iscrowd": int(crowd_every > 0 and len(anns) % crowd_every == crowd_every - 1),
                    "center_cam": c_cam,
                    "center_world": c_cam,
                    "radius": 0.05,
                    "visible_fraction": 1.0,
                }
            )
        rgb8 = cv2.GaussianBlur(rgb.astype(np.uint8), (3, 3), 0)
        write_rgb_png(root / "rgb" / f"{i:06d}.png", rgb8)
        write_depth_png(root / "depth" / f"{i:06d}.png", depth)
        images.append(
            {
                "id": i + 1,
                "file_name": f"rgb/{i:06d}.png",
                "depth_file": f"depth/{i:06d}.png",
                "width": w,
                "height": h,
                "K": K,
                "T_world_cam": np.eye(4).tolist(),
                "depth_scale": 0.001,
            }
        )
    cats = [{"id": k + 1, "name": nm, "supercategory": "ball"} for k, nm in enumerate(names)]
    write_json(
        root / "annotations.json", {"images": images, "annotations": anns, "categories": cats}
    )
    return root


def write_toy_dataset(
    root: str | os.PathLike[str], counts: dict[str, int], seed: int = 0, **kw
) -> Path:
    """Splits ``{"train": n, "val": m, ...}`` of :func:`write_toy_split` under ``root``."""
    root = Path(root)
    for j, (name, n) in enumerate(counts.items()):
        write_toy_split(root / name, n, np.random.default_rng([seed, j]), **kw)
    return root


def smoke_config(data: str | os.PathLike[str], out: str | os.PathLike[str], *extra: str):
    """``configs/train/yolov2_tiny.yaml`` shrunk to a smoke test (one epoch of 8 images at
    256x224, width 0.25, eager, 2 threads) plus the ``key=value`` overrides ``extra``."""
    from vlink.config import load_config
    from vlink.jobs import default_path, path_flags
    from vlink.training.config import TrainConfig

    return load_config(
        TrainConfig,
        default_path("configs/train/yolov2_tiny.yaml"),
        [
            *path_flags(data=data, out=out),
            "epochs=1",
            "batch_size=4",
            "limit_train=8",
            "model.input_size=[256,224]",
            "model.width=0.25",
            "threads=2",
            "compile=false",  # the compiled step has its own tests (test_training_compile.py)
            *extra,
        ],
    )
