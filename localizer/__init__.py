"""vlink.localizer: a detection box + depth -> the obstacle's 3-D centre.

>>> from vlink.localizer import localize, to_world
>>> est = localize(depth_m, box_xyxy, K, method="sphere")   # doctest: +SKIP
>>> est.center, est.radius, est.sigma                         # doctest: +SKIP
"""

from vlink.localizer.api import METHODS, localize, localize_ex, method_options
from vlink.localizer.sphere_fit import SphereFit, SphereFitRefused, fit_sphere
from vlink.localizer.types import Estimate, LocalizeResult, to_world

__all__ = [
    "METHODS",
    "Estimate",
    "LocalizeResult",
    "SphereFit",
    "SphereFitRefused",
    "fit_sphere",
    "localize",
    "localize_ex",
    "method_options",
    "to_world",
]
