"""vlink.data: Kinect v2-style RGB-D synthesis of ball scenes in pybullet.

The public surface other stages use:

- rendering: :class:`KinectCamera` (K, size, ``render(client, T_world_cam, light)``),
  :func:`connect` (pybullet DIRECT client with EGL or TinyRenderer), :class:`Light`;
- the workspace: :func:`build_workspace`, :func:`add_ball`, :func:`set_arm`,
  :func:`randomize_scene` (one random frame's scene);
- the Kinect v2 depth model: :func:`apply_kinect_noise`, :func:`axial_sigma`,
  :func:`incidence_angle`;
- datasets: :class:`SynthConfig`, :func:`synthesize` (``vlink synth`` as a function),
  :class:`DatasetSplit` / :class:`Frame` / :class:`BallLabel` (the shared reader).
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> module. Imported on first use, so ``import vlink.data.dataset`` (training,
#: evaluation) stays light and does not load pybullet.
_EXPORTS = {
    "BallLabel": "vlink.data.dataset",
    "DatasetSplit": "vlink.data.dataset",
    "Frame": "vlink.data.dataset",
    "NoiseConfig": "vlink.data.config",
    "SynthConfig": "vlink.data.config",
    "apply_kinect_noise": "vlink.data.kinect",
    "axial_sigma": "vlink.data.kinect",
    "incidence_angle": "vlink.data.kinect",
    "BulletClient": "vlink.data.render",
    "KinectCamera": "vlink.data.render",
    "Light": "vlink.data.render",
    "connect": "vlink.data.render",
    "Workspace": "vlink.data.scene",
    "add_ball": "vlink.data.scene",
    "build_workspace": "vlink.data.scene",
    "randomize_scene": "vlink.data.scene",
    "set_arm": "vlink.data.scene",
    "synthesize": "vlink.data.synth_job",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'vlink.data' has no attribute {name!r}")
    attr = "run" if name == "synthesize" else name
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])


__all__ = [
    "BallLabel",
    "BulletClient",
    "DatasetSplit",
    "Frame",
    "KinectCamera",
    "Light",
    "NoiseConfig",
    "SynthConfig",
    "Workspace",
    "add_ball",
    "apply_kinect_noise",
    "axial_sigma",
    "build_workspace",
    "connect",
    "incidence_angle",
    "randomize_scene",
    "set_arm",
    "synthesize",
]
