"""The localisation methods, registered here and nowhere else.

:data:`REGISTERED` is the one list; :data:`METHODS` (the names), :data:`MethodName` (their
``Literal``, for configs that choose one), :func:`method_options` and :func:`make_options`
are read from it. A new method is one module defining its options and its
:class:`~.method.LocalisationMethod`, plus its line here (docs/extending.md, "Add a
localisation method"); ``tests/test_core_registries.py`` runs every method listed.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Literal

from pydantic import ValidationError

from vlink.errors import InputError
from vlink.localizer.bbox_center import BBOX_CENTER, BBOX_CENTER_BC
from vlink.localizer.kmeans import KMEANS, KMEANS_BC
from vlink.localizer.method import LocalisationMethod
from vlink.localizer.options import MethodOptions
from vlink.localizer.sphere import SPHERE

#: Every method, the default (``"sphere"``) first.
REGISTERED: tuple[LocalisationMethod, ...] = (
    SPHERE,
    KMEANS,
    KMEANS_BC,
    BBOX_CENTER,
    BBOX_CENTER_BC,
)

#: Every accepted ``method`` name.
METHODS: tuple[str, ...] = tuple(m.name for m in REGISTERED)

#: A config field that names a method: ``method: MethodName = "sphere"``.
MethodName = Literal[METHODS]  # type: ignore[valid-type]

_BY_NAME: dict[str, LocalisationMethod] = {m.name: m for m in REGISTERED}


def get_method(method: str | LocalisationMethod) -> LocalisationMethod:
    """The registered method called ``method`` (a :class:`LocalisationMethod` passes as is).

    Raises:
        InputError: no method has that name.
    """
    if isinstance(method, LocalisationMethod):
        return method
    found = _BY_NAME.get(method) if isinstance(method, str) else None
    if found is None:
        raise InputError(f"unknown localisation method {method!r}; methods: {', '.join(METHODS)}")
    return found


def method_options(method: str | LocalisationMethod) -> list[str]:
    """The option names that ``method`` accepts."""
    return list(get_method(method).option_names)


def make_options(
    method: str | LocalisationMethod, options: Mapping[str, object] | None = None
) -> MethodOptions:
    """``method``'s validated, frozen options from ``options`` (its defaults for the rest).

    Raises:
        InputError: an option ``method`` does not take, or a value its rule refuses (the
            first such in ``options``' order: ``"sphere option radius=0.0: expected ..."``).
    """
    spec = get_method(method)
    if not options:
        return _defaults(spec)
    accepted = spec.option_names
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise InputError(
            f"unknown option(s) {', '.join(unknown)} for method {spec.name!r}; "
            f"accepted: {', '.join(accepted)}"
        )
    try:
        return spec.options(**options, **spec.preset)
    except ValidationError as e:
        errors = {err["loc"][0]: err for err in e.errors() if err["loc"]}
        name = next((n for n in options if n in errors), None)
        if name is None:  # a default its rule refuses: method.problems() names it
            raise InputError(f"{spec.name} options: {e.errors()[0]['msg']}") from None
        why = str(errors[name].get("ctx", {}).get("error", errors[name]["msg"]))
        raise InputError(f"{spec.name} option {name}={options[name]!r}: expected {why}") from None


def check_options(method: str | LocalisationMethod, options: Mapping[str, object]) -> None:
    """Raise the InputError :func:`make_options` would raise for ``options``, if any."""
    make_options(method, options)


@functools.cache
def _defaults(spec: LocalisationMethod) -> MethodOptions:
    return spec.options(**spec.preset)
