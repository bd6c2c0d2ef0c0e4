"""vlink.localizer: a detection box + depth -> the obstacle's 3-D centre.

>>> from vlink.localizer import localize, to_world
>>> est = localize(depth_m, box_xyxy, K, method="sphere")   # doctest: +SKIP
>>> est.center, est.radius, est.sigma                         # doctest: +SKIP
"""

from vlink.localizer.api import localize, localize_ex
from vlink.localizer.method import LocalisationMethod
from vlink.localizer.options import MethodOptions
from vlink.localizer.registry import (
    METHODS,
    REGISTERED,
    MethodName,
    get_method,
    make_options,
    method_options,
)
from vlink.localizer.sphere_fit import FitOptions, SphereFit, SphereFitRefused, fit_sphere
from vlink.localizer.types import Estimate, LocalizeResult, to_world

__all__ = [
    "METHODS",
    "REGISTERED",
    "Estimate",
    "FitOptions",
    "LocalisationMethod",
    "LocalizeResult",
    "MethodName",
    "MethodOptions",
    "SphereFit",
    "SphereFitRefused",
    "fit_sphere",
    "get_method",
    "localize",
    "localize_ex",
    "make_options",
    "method_options",
    "to_world",
]
