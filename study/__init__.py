"""vlink.study: the shared controller in simulated teleoperation studies.

Scenes (the paper's and the wide clutter distribution), scripted operators
(:class:`SimulatedOperator`), the oracle perception and the one perception factory
(:func:`make_perception`), the pybullet :class:`SimWorld`, one episode
(:func:`run_episode`), a study (:func:`run_study`), plots, the LeRobot recorder, and the
jobs ``vlink run``, ``vlink experiment`` and ``vlink demo``. See docs/controller.md.

Importing this package does not import pybullet or matplotlib: the names below are loaded
on first use.
"""

from __future__ import annotations

from vlink.lazy import lazy_exports

_EXPORTS = {
    "TeleopConfig": "vlink.study.config",
    "SimulatedOperator": "vlink.study.operators",
    "OraclePerception": "vlink.study.perception",
    "make_perception": "vlink.study.perception",
    "SimWorld": "vlink.study.sim",
    "EpisodeResult": "vlink.study.episode",
    "run_episode": "vlink.study.episode",
    "run_study": "vlink.study.study",
    "EpisodeRecorder": "vlink.study.recorder",
    "StepRecorder": "vlink.study.recorder",
    "load_dataset": "vlink.study.recorder",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
