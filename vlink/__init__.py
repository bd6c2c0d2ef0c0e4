"""vlink: obstacle-aware shared control for teleoperated arms, driven by RGB-D perception.

The pipeline's stages are subpackages (docs/design.md, "The flow"), imported one way, each
only from itself and those before it (tests/test_core_layout.py's ``ORDER``): this core
``vlink`` -> ``vlink.data`` -> ``vlink.detector`` -> ``vlink.training`` ->
``vlink.localizer`` -> ``vlink.controller`` -> ``vlink.runtime`` -> ``vlink.study`` ->
``vlink.teleop`` -> ``vlink.userstudy``. This root package holds only what every stage
shares: errors, typed configs, atomic file writes and camera geometry.
"""

from vlink.errors import ConfigError, DataError, ModelError, VlinkError

__version__ = "0.1.0"

__all__ = ["ConfigError", "DataError", "ModelError", "VlinkError", "__version__"]
