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

from vlink.lazy import lazy_exports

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
    "synthesize": "vlink.data.synth_job:run",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
