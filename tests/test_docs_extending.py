"""docs/extending.md: every example is code that runs.

Each section's first ```python block is a complete module; it is written to a temporary
folder, imported, and exercised as its section says.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "extending.md"


def section_blocks(title: str) -> list[str]:
    """The ```python blocks of the ``## title`` section, in order."""
    text = DOC.read_text(encoding="utf-8")
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m, f"docs/extending.md has no section {title!r}"
    return re.findall(r"```python\n(.*?)```", m.group(1), re.S)


def import_file(tmp_path: Path, name: str, source: str):
    path = tmp_path / f"{name}.py"
    path.write_text(source, encoding="utf-8")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    finally:
        del sys.modules[name]
    return module


def test_add_a_localisation_method(tmp_path):
    from vlink.errors import InputError
    from vlink.geometry import intrinsics
    from vlink.localizer import localize, make_options
    from vlink.localizer.analytic import add_noise, render_depth, sphere_box
    from vlink.localizer.method import problems

    module_src, registration, *_ = section_blocks("Add a localisation method")
    mod = import_file(tmp_path, "known_radius", module_src)
    method = mod.KNOWN_RADIUS
    assert problems(method) == []
    # the registration line is the shape of the registry's one list
    registry = (ROOT / "localizer" / "registry.py").read_text(encoding="utf-8")
    assert registration.split("(")[0] in registry and "KNOWN_RADIUS" in registration

    K = intrinsics(365.0, 365.0, 255.5, 211.5)
    c, r = np.array([0.1, -0.05, 1.4]), 0.04
    rng = np.random.default_rng(0)
    depth = add_noise(
        render_depth(K, (424, 512), [(c, r)], (np.array([0, 0, 1.0]), 2.0)), rng, 0.001, 0.0
    )
    box = sphere_box(K, (424, 512), c, r)
    est = localize(depth, box, K, method, radius=r)
    assert est is not None and est.method == "known_radius"
    assert np.linalg.norm(est.center - c) < 0.01
    opts = make_options(method, {"radius": r})
    assert np.array_equal(localize(depth, box, K, method, options=opts).center, est.center)
    with pytest.raises(
        InputError, match=r"known_radius option radius=0: expected a finite number > 0"
    ):
        make_options(method, {"radius": 0})
