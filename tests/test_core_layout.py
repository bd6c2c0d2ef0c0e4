"""The stages import one way (docs/design.md, "The flow"): no package imports one after it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Stages in flow order; each may import only itself and the stages before it.
#: detector/ (model definition, runtime, export) comes before training/ (loss, loop,
#: evaluation), which builds and scores detector models: the checkpoint flows the other
#: way, from training to export.
ORDER = [
    "vlink", "data", "detector", "training", "localizer", "controller", "runtime", "study",
    "userstudy",
]  # fmt: skip
FOLDER = {"vlink": "vlink", **{s: s for s in ORDER[1:]}}


def imported_stages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    stages = set()
    for n in names:
        parts = n.split(".")
        if parts[0] == "vlink":
            stages.add(parts[1] if len(parts) > 1 and parts[1] in ORDER else "vlink")
    return stages


@pytest.mark.parametrize("stage", ORDER)
def test_imports_flow_one_way(stage):
    allowed = set(ORDER[: ORDER.index(stage) + 1])
    if stage == "vlink":
        # the CLI table names job modules as strings and imports them lazily
        allowed = {"vlink"}
    bad = []
    for path in sorted((ROOT / FOLDER[stage]).rglob("*.py")):
        for s in imported_stages(path) - allowed:
            bad.append(f"{path.relative_to(ROOT)} imports vlink.{s}")
    assert not bad, "imports against the flow:\n" + "\n".join(bad)


def test_no_library_code_imports_tests():
    for stage in ORDER:
        for path in (ROOT / FOLDER[stage]).rglob("*.py"):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and node.module:
                    assert not node.module.startswith("tests"), path
                if isinstance(node, ast.Import):
                    assert not any(a.name.startswith("tests") for a in node.names), path


def test_modules_stay_small():
    big = [
        f"{p.relative_to(ROOT)} ({n} lines)"
        for stage in ORDER
        for p in (ROOT / FOLDER[stage]).rglob("*.py")
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > 600
    ]
    assert not big, "modules over 600 lines hold two ideas: " + ", ".join(big)


def test_lazy_packages_export_every_listed_name():
    import importlib

    for stage in ("data", "controller", "runtime", "study"):
        pkg = importlib.import_module(f"vlink.{stage}")
        assert pkg.__all__ == sorted(pkg.__all__) and pkg.__all__
        assert set(pkg.__all__) <= set(dir(pkg))
        with pytest.raises(AttributeError, match=f"vlink.{stage}"):
            _ = pkg.no_such_name
    import vlink.data

    assert vlink.data.synthesize.__name__ == "run"  # "module:attr" alias
