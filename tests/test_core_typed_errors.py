"""A user's bad input raises one of vlink's typed errors, never a bare ValueError.

``InputError`` (a bad argument) and ``ConfigError`` (a bad config value, also inside
pydantic validators) are ValueErrors too, so callers that catch ValueError still do.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from vlink.errors import ConfigError, InputError, VlinkError

ROOT = Path(__file__).resolve().parent.parent
#: every stage: validation is typed throughout
TYPED = ["vlink", "data", "detector", "training", "localizer", "controller", "runtime", "study",
         "teleop", "userstudy"]  # fmt: skip


def bare_value_errors(source: str) -> list[int]:
    """Lines of ``raise ValueError(...)`` / ``raise ValueError`` in ``source``."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Raise) and node.exc is not None:
            exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
            if isinstance(exc, ast.Name) and exc.id == "ValueError":
                lines.append(node.lineno)
    return sorted(lines)


@pytest.mark.parametrize("stage", TYPED)
def test_no_bare_value_error_is_raised(stage):
    bad = [
        f"{path.relative_to(ROOT)}:{line}"
        for path in sorted((ROOT / stage).rglob("*.py"))
        for line in bare_value_errors(path.read_text(encoding="utf-8"))
    ]
    assert not bad, "raise InputError or ConfigError (vlink.errors) instead: " + ", ".join(bad)


def test_the_check_finds_a_bare_value_error():
    src = "def f(x):\n    if x < 0:\n        raise ValueError(f'x={x}')\n    raise ValueError\n"
    assert bare_value_errors(src) == [3, 4]
    assert (
        bare_value_errors("raise InputError('x')\ntry:\n    pass\nexcept ValueError:\n    raise\n")
        == []
    )


def test_typed_errors_are_value_errors_and_vlink_errors():
    for cls in (InputError, ConfigError):
        assert issubclass(cls, ValueError) and issubclass(cls, VlinkError)


def test_a_bad_argument_raises_input_error_a_caller_may_catch_as_value_error():
    import numpy as np

    from vlink.training.anchors import kmeans_anchors
    from vlink.training.budget import StepClock

    with pytest.raises(InputError, match="no boxes"):
        kmeans_anchors(np.zeros((0, 2)), 5, np.random.default_rng(0))
    with pytest.raises(ValueError, match="no step timed yet"):
        StepClock(0.0).step_s()


def test_a_bad_config_value_is_a_config_error_naming_it():
    from vlink.config import validate_config
    from vlink.data.config import CameraConfig

    with pytest.raises(ConfigError, match=r"far \(1.0\) must exceed near \(2.0\)"):
        validate_config(CameraConfig, {"near": 2.0, "far": 1.0})
