"""What a localisation method is: a name, its options model and the function that runs it.

A method's module (``sphere.py``, ``kmeans.py``, ``bbox_center.py``) defines its
:class:`~vlink.localizer.options.MethodOptions` subclass, a function

    run(depth (H, W) float [m], box (4,) float64 edge xyxy [px], K (3, 3) float64,
        options) -> LocalizeResult

on checked inputs (:func:`vlink.localizer.crop.check_inputs`; the camera frame, metres),
and one :class:`LocalisationMethod` per name it answers to. ``vlink.localizer.registry``
lists them (docs/extending.md, "Add a localisation method").
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Generic, TypeVar

import numpy as np

from vlink.localizer.options import MethodOptions, field_rule
from vlink.localizer.types import LocalizeResult

O = TypeVar("O", bound=MethodOptions)


@dataclass(frozen=True, eq=False)  # compared and hashed by identity
class LocalisationMethod(Generic[O]):
    """One registered method.

    Attributes:
        name: what ``method=`` and the configs call it (``"sphere"``, ``"kmeans+bc"``).
        options: its options model; every field carries an option rule.
        run: ``run(depth, box, K, options) -> LocalizeResult`` (module docstring).
        preset: options the name fixes (``{"bias_correction": True}`` for ``"kmeans+bc"``);
            a caller cannot set them.
        summary: one line for listings and errors.
        prepare: imports the method's heavy libraries ahead of the first frame, or None.
    """

    name: str
    options: type[O]
    run: Callable[[np.ndarray, np.ndarray, np.ndarray, O], LocalizeResult]
    preset: Mapping[str, object] = field(default_factory=lambda: MappingProxyType({}))
    summary: str = ""
    prepare: Callable[[], None] | None = None

    @property
    def option_names(self) -> tuple[str, ...]:
        """The options a caller may set, in the model's order (``preset`` excluded)."""
        return tuple(n for n in self.options.model_fields if n not in self.preset)


def problems(method: LocalisationMethod) -> list[str]:
    """What keeps ``method`` from being registered (empty when nothing does).

    A name without spaces; an options model derived from :class:`MethodOptions` whose
    every field has an option rule that its default (and ``preset``'s value) passes;
    ``preset`` naming fields of it; a ``run`` taking ``(depth, box, K, options)``.
    """
    out: list[str] = []
    if not method.name or method.name != method.name.strip() or " " in method.name:
        out.append(f"name {method.name!r} is empty or holds spaces")
    if not (isinstance(method.options, type) and issubclass(method.options, MethodOptions)):
        return [*out, f"{method.name}: options {method.options!r} is not a MethodOptions model"]
    fields = method.options.model_fields
    for name, f in fields.items():
        rule_ = field_rule(method.options, name)
        if rule_ is None:
            out.append(f"{method.name}: option {name} has no rule (annotate it with rule(...))")
        elif (why := rule_.check(method.preset.get(name, f.default))) is not None:
            out.append(f"{method.name}: option {name}'s default fails its rule: expected {why}")
    out += [f"{method.name}: preset {k} is no option" for k in method.preset if k not in fields]
    try:
        n_args = len(inspect.signature(method.run).parameters)
    except (TypeError, ValueError):
        n_args = -1
    if n_args != 4:
        out.append(f"{method.name}: run must take (depth, box, K, options), takes {n_args}")
    return out
