"""Packages whose public names are imported on first use (PEP 562).

A stage's ``__init__.py`` lists its public surface once; the modules behind it load only
when a name is used, so ``import vlink.data.dataset`` does not pull in pybullet, nor
``import vlink.controller.perception`` matplotlib.

>>> __getattr__, __dir__, __all__ = lazy_exports("pkg", {"f": "pkg.mod", "g": "pkg.mod:h"})
>>> __all__
['f', 'g']
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from typing import Any


def lazy_exports(
    package: str, exports: dict[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]], list[str]]:
    """``(__getattr__, __dir__, __all__)`` for ``package``.

    Args:
        package: the package's ``__name__``.
        exports: public name -> ``"module"`` (same attribute name) or ``"module:attr"``.
    """
    names = sorted(exports)

    def __getattr__(name: str) -> Any:
        target = exports.get(name)
        if target is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module, _, attr = target.partition(":")
        value = getattr(importlib.import_module(module), attr or name)
        setattr(sys.modules[package], name, value)  # later lookups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *names})

    return __getattr__, __dir__, names
