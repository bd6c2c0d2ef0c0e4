"""The values each localisation option accepts, checked once before any work.

:func:`check_options` is called by :func:`vlink.localizer.api.localize_ex` and by
``vlink eval-loc``'s config, so a bad value fails at once with the option's name, never as a
library's traceback halfway through an evaluation or as a ``None`` whose reason blames the
data (a radius of 0 used to read "no sphere hypothesis with a radius in [0.02, 0.15] m").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

from vlink.localizer.irls import LOSSES


def _number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _int(lo: int) -> Callable[[object], str | None]:
    def check(v: object) -> str | None:
        ok = isinstance(v, int) and not isinstance(v, bool) and v >= lo
        return None if ok else f"an integer >= {lo}"

    return check


def _float(
    lo: float, hi: float = math.inf, open_lo: bool = False
) -> Callable[[object], str | None]:
    def check(v: object) -> str | None:
        ok = _number(v) and (v > lo if open_lo else v >= lo) and v <= hi
        bound = f"> {lo:g}" if open_lo else f">= {lo:g}"
        return (
            None
            if ok
            else f"a finite number {bound}" + (f" and <= {hi:g}" if hi < math.inf else "")
        )

    return check


def _range(v: object) -> str | None:
    ok = isinstance(v, list | tuple) and len(v) == 2 and all(_number(x) for x in v)
    return None if ok and 0 < v[0] < v[1] else "(low, high) with 0 < low < high"


def _bool(v: object) -> str | None:
    return None if isinstance(v, bool) else "true or false"


def _radius(v: object) -> str | None:
    return None if v is None or (_number(v) and v > 0) else "null (fit it) or a radius > 0 m"


def _window(v: object) -> str | None:
    ok = isinstance(v, int) and not isinstance(v, bool) and v >= 1 and v % 2 == 1
    return None if ok else "a positive odd number of pixels"


def _one_of(*names: str) -> Callable[[object], str | None]:
    return lambda v: None if v in names else f"one of {', '.join(names)}"


_SHARE = _float(0.0, 1.0)
_POSITIVE = _float(0.0, open_lo=True)
_NON_NEGATIVE = _float(0.0)

#: option name -> its check (None where the value is fine, else what it must be)
RULES: dict[str, Callable[[object], str | None]] = {
    # sphere
    "seed": _int(0),
    "radius": _radius,
    "radius_range": _range,
    "box_ratio_range": _range,
    "depth_window": _POSITIVE,
    "inlier_tol": _POSITIVE,
    "n_hypotheses": _int(1),
    "max_points": _int(4),
    "min_inliers": _int(4),
    "min_inlier_fraction": _SHARE,
    "max_residual": _POSITIVE,
    "max_center_sigma": _POSITIVE,
    "max_incidence_deg": _float(0.0, 90.0, open_lo=True),
    "lateral_sigma_px": _NON_NEGATIVE,
    "lateral_iterations": _int(0),
    "loss": _one_of(*sorted(LOSSES)),
    "solver": _one_of("irls", "scipy"),
    "box_radius_fallback": _bool,
    "min_box_fill": _SHARE,
    "flat_ratio": _NON_NEGATIVE,
    "flat_snr": _NON_NEGATIVE,
    "min_disc_support": _SHARE,
    "box_sigma_px": _NON_NEGATIVE,
    # kmeans
    "bias_correction": _bool,
    "random_state": _int(0),
    "n_init": _int(1),
    "outlier_removal": _bool,
    "nb_neighbors": _int(1),
    "std_ratio": _POSITIVE,
    "min_points": _int(1),
    # bbox_center
    "window": _window,
}


def check_options(method: str, options: Mapping[str, object]) -> None:
    """ValueError naming the first option of ``method`` whose value it cannot take."""
    for name, value in options.items():
        rule = RULES.get(name)
        why = rule(value) if rule is not None else None
        if why is not None:
            raise ValueError(f"{method} option {name}={value!r}: expected {why}")
