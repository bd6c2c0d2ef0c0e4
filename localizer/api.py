"""``localize(depth_m, box_xyxy, K, method=...)``: one box + depth -> the ball's 3-D centre.

Methods (camera frame, metres; docs/design.md, "Python API"; the list is
:data:`~.registry.REGISTERED`):

- ``"sphere"`` (default, the one to deploy): robust sphere fit (:mod:`.sphere`) to the
  box's near points; unbiased, with a covariance.
- ``"kmeans"``: the paper's K-means centroid (:mod:`.kmeans`), about 2r/3 in front of the centre.
- ``"bbox_center"``: the deprojected depth at the box centre (:mod:`.bbox_center`), about r
  in front.
- ``"kmeans+bc"``, ``"bbox_center+bc"``: the same with ``bias_correction=True``.

A method's options are keywords (``localize(..., "sphere", radius=0.05)``) or one
validated object (``options=make_options("sphere", {"radius": 0.05})``), checked before any
work. :func:`localize` returns None when there is no estimate; :func:`localize_ex` returns
a :class:`~.types.LocalizeResult` that also says why. Malformed arguments (shapes, dtypes,
an unknown method or option) raise :class:`~vlink.errors.InputError` (a ValueError and a
VlinkError); bad data (no valid depth, a box outside the image, a flat patch, an
implausible fit) give None with a reason.

>>> import numpy as np
>>> from vlink.geometry import intrinsics
>>> K = intrinsics(365.0, 365.0, 255.5, 211.5)
>>> localize_ex(np.zeros((424, 512), np.float32), [250, 200, 270, 220], K).reason
'0 points, a sphere needs at least 4'
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from vlink.errors import InputError
from vlink.localizer.crop import check_inputs
from vlink.localizer.method import LocalisationMethod
from vlink.localizer.options import MethodOptions
from vlink.localizer.registry import METHODS, get_method, make_options, method_options
from vlink.localizer.types import Estimate, LocalizeResult

__all__ = ["METHODS", "localize", "localize_ex", "method_options"]


def localize_ex(
    depth_m: ArrayLike,
    box_xyxy: ArrayLike,
    K: ArrayLike,
    method: str | LocalisationMethod = "sphere",
    options: MethodOptions | None = None,
    **kwargs: object,
) -> LocalizeResult:
    """Localise the ball in one box; the result says why when there is no estimate.

    Args:
        depth_m: (H, W) float depth [m], 0 or NaN invalid.
        box_xyxy: (4,) edge-coordinate box [px] (``0 <= x1 <= x2 <= W`` expected; a box
            reaching past the image is clipped).
        K: (3, 3) intrinsics in pixel-index coordinates.
        method: one of :data:`METHODS`, or a :class:`~.method.LocalisationMethod`.
        options: the method's options as one object (:func:`~.registry.make_options`), or
            None for ``kwargs``.
        **kwargs: the method's options as keywords (:func:`method_options`).

    Raises:
        InputError: malformed arguments, unknown method or option, an option's value out
            of its range (:mod:`.options`), or both ``options`` and keywords.
    """
    spec = get_method(method)
    if options is None:
        options = make_options(spec, kwargs)
    elif kwargs:
        raise InputError(f"give {spec.name}'s options as one object or as keywords, not both")
    elif not isinstance(options, spec.options):
        raise InputError(
            f"method {spec.name!r} takes {spec.options.__name__}, got {type(options).__name__}"
        )
    elif any(getattr(options, k) != v for k, v in spec.preset.items()):
        raise InputError(f"method {spec.name!r} fixes {dict(spec.preset)} in its options")
    depth, box, K = check_inputs(depth_m, box_xyxy, K)
    return spec.run(depth, box, K, options)


def localize(
    depth_m: ArrayLike,
    box_xyxy: ArrayLike,
    K: ArrayLike,
    method: str | LocalisationMethod = "sphere",
    options: MethodOptions | None = None,
    **kwargs: object,
) -> Estimate | None:
    """The ball's centre in one box (camera frame, metres), or None (see :func:`localize_ex`)."""
    return localize_ex(depth_m, box_xyxy, K, method, options, **kwargs).estimate
