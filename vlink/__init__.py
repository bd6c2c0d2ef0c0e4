"""vlink: obstacle-aware shared control for teleoperated arms, driven by RGB-D perception.

The pipeline's stages are subpackages (docs/design.md, "The flow"), imported one way:
``vlink.data`` -> ``vlink.training`` -> ``vlink.detector`` -> ``vlink.localizer``
-> ``vlink.controller`` -> ``vlink.runtime``. This root package holds only what every
stage shares: errors, typed configs, atomic file writes and camera geometry.
"""

from vlink.errors import ConfigError, DataError, ModelError, VlinkError

__version__ = "0.1.0"

__all__ = ["ConfigError", "DataError", "ModelError", "VlinkError", "__version__"]
