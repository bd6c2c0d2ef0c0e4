"""One synthesised frame, from its index: scene -> render -> Kinect noise -> labels -> files.

A :class:`FrameMaker` owns one pybullet DIRECT client with the workspace built once; each
frame's randomness comes only from ``np.random.default_rng([seed, frame_index])``, and every
per-frame body and setting is reset, so any process makes the same bytes for frame ``i``
whatever it made before.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vlink.data.config import SynthConfig
from vlink.data.kinect import apply_kinect_noise, rounded_gaussian_lut
from vlink.data.labels import ball_annotations
from vlink.data.render import KinectCamera, connect
from vlink.data.scene import Scene, build_workspace, randomize_scene
from vlink.data.writer import DEPTH_SCALE, frame_name, split_of, write_frame


def frame_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of frame ``index``: all of the frame's randomness comes from it."""
    return np.random.default_rng([seed, index])


@dataclass
class FrameData:
    """A frame in memory: noisy rgb/depth, the clean depth, and its labels."""

    index: int
    split: str
    local: int
    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    depth_clean_m: NDArray[np.float32]
    image: dict[str, Any]
    annotations: list[dict[str, Any]]
    scene: Scene


class FrameMaker:
    """Makes frames of one config in one process (one pybullet client)."""

    def __init__(self, cfg: SynthConfig) -> None:
        self.cfg = cfg
        self.client = connect(cfg.camera.renderer)
        self.workspace = build_workspace(self.client)
        self.camera = KinectCamera.from_config(cfg.camera)

    @property
    def renderer(self) -> str:
        return self.client.renderer

    def make(self, index: int) -> FrameData:
        """Render frame ``index`` (global, 0 <= index < cfg.frames)."""
        cfg = self.cfg
        split, local = split_of(index, cfg)
        rng = frame_rng(cfg.seed, index)
        scene = randomize_scene(self.workspace, rng, cfg)
        try:
            rgb, depth_clean, _ = self.camera.render(
                self.client, scene.T_world_cam, scene.light, segmentation=False
            )
        finally:
            scene.clear(self.client)
        K = self.camera.K
        depth = apply_kinect_noise(depth_clean, K, cfg.noise, rng)
        if cfg.noise.enabled and cfg.appearance.rgb_noise_std > 0:
            lut = rounded_gaussian_lut(cfg.appearance.rgb_noise_std, np.int16)
            noisy = rgb.astype(np.int16) + lut.take(rng.integers(0, 256, rgb.shape, dtype=np.uint8))
            rgb = np.clip(noisy, 0, 255).astype(np.uint8)
        balls = [(b.class_id + 1, b.center_world, b.radius) for b in scene.balls]
        anns = ball_annotations(
            balls, K, scene.T_world_cam, cfg.balls.min_visible_pixels, depth_clean
        )
        name = frame_name(local)
        image = {
            "id": local,
            "file_name": f"rgb/{name}.png",
            "depth_file": f"depth/{name}.png",
            "width": self.camera.width,
            "height": self.camera.height,
            "K": K.tolist(),
            "T_world_cam": scene.T_world_cam.tolist(),
            "depth_scale": DEPTH_SCALE,
            "frame_index": index,
            "renderer": self.renderer,
            "light": asdict(scene.light),  # direction, colour, shading, shadow
        }
        return FrameData(index, split, local, rgb, depth, depth_clean, image, anns, scene)

    def write(self, out: Path, index: int) -> int:
        """Make frame ``index`` and write its files; return its number of annotations."""
        f = self.make(index)
        write_frame(out, f.split, f.local, f.rgb, f.depth_m, f.image, f.annotations)
        return len(f.annotations)

    def close(self) -> None:
        self.client.disconnect()


# -- worker-process side of the pool (spawn / forkserver: no pybullet state is inherited) --

_MAKER: FrameMaker | None = None
_OUT: Path | None = None


def _init_worker(cfg_json: str, out: str, lp_threads: int | None) -> None:
    global _MAKER, _OUT
    if lp_threads:
        os.environ["LP_NUM_THREADS"] = str(lp_threads)
    _MAKER = FrameMaker(SynthConfig.model_validate_json(cfg_json))
    _OUT = Path(out)


def _work(index: int) -> tuple[int, str, int]:
    assert _MAKER is not None and _OUT is not None  # set by _init_worker
    return index, _MAKER.renderer, _MAKER.write(_OUT, index)
