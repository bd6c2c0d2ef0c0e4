"""A localisation method's options: one frozen pydantic model, every field with its rule.

Each method declares its options as a :class:`MethodOptions` subclass whose fields are
annotated with a :func:`rule` (or one of the shared field types below). The rule checks a
value and returns None, or what the value must be; the value itself is kept exactly as
given (a ``np.float32`` radius stays one, a range given as an array stays an array), so an
estimate does not depend on how an option was spelt. Defaults are checked too, so a rule a
default fails is found the first time the class is used.

:func:`vlink.localizer.registry.make_options` builds a method's options from keyword
values and turns a refused value into an :class:`~vlink.errors.InputError` naming the
method, the option and what it expects; ``vlink eval-loc``'s config does the same at load.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, WrapValidator

from vlink.errors import InputError
from vlink.localizer.irls import LOSSES

#: a value -> None where it is fine, else what it must be ("a finite number > 0")
Check = Callable[[object], str | None]


class OptionRule:
    """The check of one option's value (kept in the field's metadata, read by the tests)."""

    def __init__(self, check: Check) -> None:
        self.check = check

    def __call__(self, value: Any, handler: Any) -> Any:
        why = self.check(value)
        if why is not None:
            raise InputError(why)
        return value  # as given: pydantic's coercion is not run


def rule(check: Check) -> WrapValidator:
    """Annotate a field with ``check``: ``x: Annotated[float, rule(positive)] = 1.0``."""
    return WrapValidator(OptionRule(check))


def field_rule(model: type[BaseModel], name: str) -> OptionRule | None:
    """The :class:`OptionRule` of ``model``'s field ``name``, or None where it has none."""
    for meta in model.model_fields[name].metadata:
        if isinstance(meta, WrapValidator) and isinstance(meta.func, OptionRule):
            return meta.func
    return None


class MethodOptions(BaseModel):
    """Base of every method's options: unknown names refused, frozen, defaults checked."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


# -- checks --------------------------------------------------------------------------------
def _number(v: object) -> bool:
    """A finite real number: Python's or numpy's (both register as numbers.Real)."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _whole(v: object) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def at_least(lo: int) -> Check:
    """An integer >= ``lo``."""

    def check(v: object) -> str | None:
        return None if _whole(v) and v >= lo else f"an integer >= {lo}"

    return check


def number(lo: float, hi: float = math.inf, open_lo: bool = False) -> Check:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` with ``open_lo``)."""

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


def interval(strict_low: bool) -> Check:
    """(low, high), low < high; low > 0 (``strict_low``) or >= 0."""

    def check(v: object) -> str | None:
        pair = _pair(v)
        ok = pair is not None and (pair[0] > 0 if strict_low else pair[0] >= 0)
        ok = ok and pair[0] < pair[1]
        return None if ok else f"(low, high) with 0 {'<' if strict_low else '<='} low < high"

    return check


def seed_check(v: object) -> str | None:
    """What numpy's default_rng takes: a non-negative integer or a sequence of them."""
    if _whole(v) and v >= 0:
        return None
    try:
        items = list(v) if not isinstance(v, str | bytes) else None
    except TypeError:
        items = None
    ok = bool(items) and all(_whole(x) and x >= 0 for x in items)
    return None if ok else "an integer >= 0, or a list of them"


def boolean(v: object) -> str | None:
    return None if isinstance(v, bool | np.bool_) else "true or false"


def known_radius(v: object) -> str | None:
    return None if v is None or (_number(v) and v > 0) else "null (fit it) or a radius > 0 m"


def odd_window(v: object) -> str | None:
    return None if _whole(v) and v >= 1 and v % 2 == 1 else "a positive odd number of pixels"


def one_of(*names: str) -> Check:
    return lambda v: None if v in names else f"one of {', '.join(names)}"


def random_state_check(v: object) -> str | None:
    return None if v is None or (_whole(v) and v >= 0) else "null or an integer >= 0"


def n_init_check(v: object) -> str | None:
    return None if v == "auto" or (_whole(v) and v >= 1) else "auto or an integer >= 1"


# -- field types shared by the methods ----------------------------------------------------
Share = Annotated[float, rule(number(0.0, 1.0))]  #: in [0, 1]
Positive = Annotated[float, rule(number(0.0, open_lo=True))]  #: > 0
NonNegative = Annotated[float, rule(number(0.0))]  #: >= 0
Flag = Annotated[bool, rule(boolean)]
RadiusRange = Annotated[tuple[float, float], rule(interval(strict_low=True))]  #: [m]
Seed = Annotated[int | Sequence[int], rule(seed_check)]
Loss = Annotated[str, rule(one_of(*sorted(LOSSES)))]
Solver = Annotated[Literal["irls", "scipy"], rule(one_of("irls", "scipy"))]
