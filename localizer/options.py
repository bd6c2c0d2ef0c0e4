"""The values each localisation option accepts, checked once before any work.

:func:`check_options` is called by :func:`vlink.localizer.api.localize_ex` and by
``vlink eval-loc``'s config, so a bad value fails at once with the option's name, never as a
library's traceback halfway through an evaluation or as a ``None`` whose reason blames the
data (a radius of 0 used to read "no sphere hypothesis with a radius in [0.02, 0.15] m").
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping

import numpy as np

from vlink.errors import InputError
from vlink.localizer.irls import LOSSES


def _number(v: object) -> bool:
    """A finite real number: Python's or numpy's (both register as numbers.Real)."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _whole(v: object) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _int(lo: int) -> Callable[[object], str | None]:
    def check(v: object) -> str | None:
        return None if _whole(v) and v >= lo else f"an integer >= {lo}"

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


def _pair(v: object) -> list | None:
    """``v`` as a list of two finite numbers (a list, tuple or array), else None."""
    try:
        items = list(np.asarray(v, dtype=object).ravel()) if np.ndim(v) == 1 else None
    except (TypeError, ValueError):
        return None
    return items if items is not None and len(items) == 2 and all(map(_number, items)) else None


def _range(strict_low: bool) -> Callable[[object], str | None]:
    """(low, high), low < high; low > 0 (``strict_low``) or >= 0."""

    def check(v: object) -> str | None:
        pair = _pair(v)
        ok = pair is not None and (pair[0] > 0 if strict_low else pair[0] >= 0)
        ok = ok and pair[0] < pair[1]
        return None if ok else f"(low, high) with 0 {'<' if strict_low else '<='} low < high"

    return check


def _seed(v: object) -> str | None:
    """What numpy's default_rng takes: a non-negative integer or a sequence of them."""
    if _whole(v) and v >= 0:
        return None
    try:
        items = list(v) if not isinstance(v, str | bytes) else None
    except TypeError:
        items = None
    ok = bool(items) and all(_whole(x) and x >= 0 for x in items)
    return None if ok else "an integer >= 0, or a list of them"


def _bool(v: object) -> str | None:
    return None if isinstance(v, bool | np.bool_) else "true or false"


def _radius(v: object) -> str | None:
    return None if v is None or (_number(v) and v > 0) else "null (fit it) or a radius > 0 m"


def _window(v: object) -> str | None:
    return None if _whole(v) and v >= 1 and v % 2 == 1 else "a positive odd number of pixels"


def _one_of(*names: str) -> Callable[[object], str | None]:
    return lambda v: None if v in names else f"one of {', '.join(names)}"


def _random_state(v: object) -> str | None:
    return None if v is None or (_whole(v) and v >= 0) else "null or an integer >= 0"


def _n_init(v: object) -> str | None:
    return None if v == "auto" or (_whole(v) and v >= 1) else "auto or an integer >= 1"


_SHARE = _float(0.0, 1.0)
_POSITIVE = _float(0.0, open_lo=True)
_NON_NEGATIVE = _float(0.0)

#: option name -> its check (None where the value is fine, else what it must be)
RULES: dict[str, Callable[[object], str | None]] = {
    # sphere
    "seed": _seed,
    "radius": _radius,
    "radius_range": _range(strict_low=True),
    "box_ratio_range": _range(strict_low=False),
    "depth_window": _POSITIVE,
    "inlier_tol": _POSITIVE,
    "n_hypotheses": _int(1),
    "max_points": _int(4),
    "min_inliers": _int(0),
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
    "random_state": _random_state,
    "n_init": _n_init,
    "outlier_removal": _bool,
    "nb_neighbors": _int(1),
    "std_ratio": _POSITIVE,
    "min_points": _int(1),
    # bbox_center
    "window": _window,
}


def check_options(method: str, options: Mapping[str, object]) -> None:
    """InputError naming the first option of ``method`` whose value it cannot take."""
    for name, value in options.items():
        rule = RULES.get(name)
        why = rule(value) if rule is not None else None
        if why is not None:
            raise InputError(f"{method} option {name}={value!r}: expected {why}")
