"""vlink.controller: the virtual-link shared controller and its simulated teleoperation study.

The control law (free of pybullet): :class:`ArmModel` (Pinocchio kinematics, real iiwa
limits, tool point), eq. (1) :func:`dls_inverse`, the virtual chain
(:class:`VirtualChain`), eq. (5) :class:`SharedController` (activation, weighted
projection, drift correction, eq. (6) damper feedback, limits). The study: the
:class:`MasterDevice` and :class:`ObstaclePerception` interfaces with simulated operators
and :class:`OraclePerception`, the pybullet :class:`SimWorld`, :func:`run_episode` and
:func:`run_study`. See docs/controller.md.

Importing this package does not import pybullet or matplotlib: the names below are loaded
on first use (``from vlink.controller.perception import ...`` stays light too).
"""

from __future__ import annotations

from vlink.lazy import lazy_exports

_EXPORTS = {
    "ArmModel": "vlink.controller.kinematics",
    "ControllerConfig": "vlink.controller.config",
    "TeleopConfig": "vlink.controller.config",
    "dls_inverse": "vlink.controller.dls",
    "damper_force": "vlink.controller.feedback",
    "VirtualChain": "vlink.controller.virtual_chain",
    "SharedController": "vlink.controller.shared",
    "StepResult": "vlink.controller.shared",
    "MasterDevice": "vlink.controller.master",
    "SimulatedOperator": "vlink.controller.master",
    "ObstacleEstimate": "vlink.controller.perception",
    "ObstaclePerception": "vlink.controller.perception",
    "OraclePerception": "vlink.controller.perception",
    "WorldState": "vlink.controller.perception",
    "make_perception": "vlink.controller.perception",
    "SimWorld": "vlink.controller.sim",
    "EpisodeResult": "vlink.controller.episode",
    "run_episode": "vlink.controller.episode",
    "run_study": "vlink.controller.study",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
