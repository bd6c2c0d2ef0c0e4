"""The naive baseline: the depth at the box centre, deprojected.

The box centre ``(u_c, v_c)`` in pixel-index coordinates (``vlink.geometry.box_center_index``)
is deprojected at ``z`` = the median of the valid depths in a ``window x window`` patch
around it: ``p = z ((u_c - cx)/fx, (v_c - cy)/fy, 1)``. The ray through the centre meets
the ball's near surface, so ``p`` sits about r in front of the centre (paper, section 3.2,
argues against this method; it is kept as the baseline). ``bias_correction`` moves it
``r_box`` further along its ray, with ``r_box`` from the box size (:mod:`.bias`).
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Annotated

import numpy as np

from vlink.geometry import box_center_index, deproject
from vlink.localizer.bias import BOX_CENTER_OFFSET, naive_result, radius_from_box
from vlink.localizer.crop import crop_box, pixel_range
from vlink.localizer.method import LocalisationMethod
from vlink.localizer.options import Flag, MethodOptions, NonNegative, RadiusRange, odd_window, rule
from vlink.localizer.types import LocalizeResult, failure


class BBoxCenterOptions(MethodOptions):
    """Options of ``"bbox_center"`` and ``"bbox_center+bc"``.

    Attributes:
        window: odd side of the median patch [px].
        bias_correction: push the estimate ``r_box`` along the ray (fixed to true by
            ``bbox_center+bc``).
        radius_range: radii [m] the box may imply; outside it the box is refused.
        flat_ratio: refuse when the near depth in the box is flat (:func:`.crop.flat_reason`).
    """

    window: Annotated[int, rule(odd_window)] = 5
    bias_correction: Flag = False
    radius_range: RadiusRange = (0.02, 0.15)
    flat_ratio: NonNegative = 0.1


def bbox_center(
    depth: np.ndarray, box: np.ndarray, K: np.ndarray, o: BBoxCenterOptions
) -> LocalizeResult:
    """Deprojected median depth at the box centre (checked inputs: :func:`.crop.check_inputs`).

    Args:
        depth: (H, W) float depth [m]; box: (4,) edge xyxy [px]; K: (3, 3).
        o: the options (:class:`BBoxCenterOptions`).
    """
    window = o.window
    crop = crop_box(depth, box, K)
    if isinstance(crop, str):
        return failure(crop)
    uc, vc = box_center_index(crop.box_xyxy)
    iu, iv, h = round(uc), round(vc), window // 2
    # the window, cut to the box's pixels (a box narrower than it would take the median of
    # what lies beside the ball); crop_box has cut the box to the image
    u0, u1 = pixel_range(crop.box_xyxy[0], crop.box_xyxy[2])
    v0, v1 = pixel_range(crop.box_xyxy[1], crop.box_xyxy[3])
    iu, iv = min(max(iu, u0), u1 - 1), min(max(iv, v0), v1 - 1)  # round() halves to even
    patch = np.asarray(
        depth[max(iv - h, v0) : min(iv + h + 1, v1), max(iu - h, u0) : min(iu + h + 1, u1)],
        dtype=np.float64,
    )
    with np.errstate(invalid="ignore"):
        z = patch[np.isfinite(patch) & (patch > 0)]
    if len(z) == 0:
        return failure(f"no valid depth in the {window}x{window} window at the box centre")
    zc = float(np.median(z))
    p = deproject(uc, vc, zc, K)
    r_box = radius_from_box(crop.box_xyxy, p, K, BOX_CENTER_OFFSET)
    return naive_result(
        p,
        r_box,
        crop.points[crop.z <= zc + r_box],
        method="bbox_center",
        offset=BOX_CENTER_OFFSET,
        radius_range=o.radius_range,
        flat_ratio=o.flat_ratio,
        bias_correction=o.bias_correction,
        n_points=len(z),
        residual_m=float(np.sqrt(np.mean((z - zc) ** 2))),
    )


BBOX_CENTER = LocalisationMethod(
    "bbox_center",
    BBoxCenterOptions,
    bbox_center,
    summary="the deprojected depth at the box centre, about r in front",
)
BBOX_CENTER_BC = LocalisationMethod(
    "bbox_center+bc",
    BBoxCenterOptions,
    bbox_center,
    preset=MappingProxyType({"bias_correction": True}),
    summary="the box centre's depth moved back along its ray by r",
)
