"""vlink.controller: the virtual-link shared control law and the seams it is hosted through.

The control law (free of pybullet): :class:`ArmModel` (Pinocchio kinematics, real iiwa
limits, tool point), eq. (1) :func:`dls_inverse`, the virtual chain
(:class:`VirtualChain`), eq. (5) :class:`SharedController` (activation, weighted
projection, drift correction, eq. (6) damper feedback, limits, whole-arm protection). The
seams: :class:`MasterDevice`, :class:`Operator`, :class:`Robot`, :class:`Clock`
(:mod:`vlink.controller.protocols`) and :class:`ObstaclePerception`. The study that runs it
in simulation is :mod:`vlink.study`. See docs/controller.md.

Importing this package does not import Pinocchio: the names below are loaded on first use.
"""

from __future__ import annotations

from vlink.lazy import lazy_exports

_EXPORTS = {
    "ArmModel": "vlink.controller.kinematics",
    "ControllerConfig": "vlink.controller.config",
    "dls_inverse": "vlink.controller.dls",
    "damper_force": "vlink.controller.feedback",
    "VirtualChain": "vlink.controller.virtual_chain",
    "SharedController": "vlink.controller.shared",
    "StepResult": "vlink.controller.shared",
    "Clock": "vlink.controller.protocols",
    "DeviceError": "vlink.controller.protocols",
    "MasterDevice": "vlink.controller.protocols",
    "MasterReading": "vlink.controller.protocols",
    "Operator": "vlink.controller.protocols",
    "Robot": "vlink.controller.protocols",
    "RobotState": "vlink.controller.protocols",
    "ObstacleEstimate": "vlink.controller.perception",
    "ObstaclePerception": "vlink.controller.perception",
    "WorldState": "vlink.controller.perception",
}

__getattr__, __dir__, __all__ = lazy_exports(__name__, _EXPORTS)
