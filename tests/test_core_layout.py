"""The stages import one way (docs/design.md, "The flow"): no package imports one after it."""

from __future__ import annotations

import ast
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Stages in flow order; each may import only itself and the stages before it.
#: detector/ (model definition, runtime, export) comes before training/ (loss, loop,
#: evaluation), which builds and scores detector models: the checkpoint flows the other
#: way, from training to export.
ORDER = [
    "vlink", "data", "detector", "training", "localizer", "controller", "runtime", "study",
    "teleop", "userstudy",
]  # fmt: skip
FOLDER = {"vlink": "vlink", **{s: s for s in ORDER[1:]}}


#: String tables of job modules that the console imports on call (``vlink <job>``,
#: ``vlink config <job>``, the output folders a job recognises): the core names every
#: stage's jobs there by design. (file, the table's name)
JOB_TABLES = {("vlink/cli.py", "JOBS"), ("vlink/config_job.py", "CONFIGS"),
              ("vlink/jobs.py", "OUTPUT_CONFIGS")}  # fmt: skip
_MODULE_PATH = re.compile(r"vlink(\.\w+)+(:[\w.]+)?")
_IMPORTERS = {"import_module", "__import__"}


def _strings(node: ast.AST) -> list[str]:
    """String constants in ``node`` (through tuples and lists), and an f-string's leading
    constant part (``f"vlink.detector.{name}"`` -> ``"vlink.detector."``)."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, ast.JoinedStr) and node.values:
        first = node.values[0]
        return [first.value] if isinstance(first, ast.Constant) else []
    if isinstance(node, ast.Tuple | ast.List):
        return [s for e in node.elts for s in _strings(e)]
    return []


def referenced_modules(source: str, rel: str = "") -> set[str]:
    """The vlink modules a source imports: ``import`` and ``from`` statements,
    ``importlib.import_module("...")`` and ``__import__("...")`` with a literal name, and
    module paths (``"vlink.x.y"``, ``"vlink.x.y:attr"``) among a dict's keys or values: the
    lazy-export tables of ``vlink/lazy.py``. ``rel``'s :data:`JOB_TABLES` are left out."""
    tree = ast.parse(source)
    names: set[str] = set()
    skip: set[int] = set()
    for node in ast.walk(tree):
        targets = node.targets if isinstance(node, ast.Assign) else []
        if isinstance(node, ast.AnnAssign):
            targets = [node.target]
        if any(isinstance(t, ast.Name) and (rel, t.id) in JOB_TABLES for t in targets):
            skip.update(id(n) for n in ast.walk(node.value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
        elif isinstance(node, ast.Call) and node.args:
            f = node.func
            fname = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if fname in _IMPORTERS:
                names.update(_strings(node.args[0]))
        elif isinstance(node, ast.Dict) and id(node) not in skip:
            for item in [*node.keys, *node.values]:
                if item is not None:
                    strings = _strings(item)
                    names.update(x for x in strings if _MODULE_PATH.fullmatch(x))
    return {n.partition(":")[0].rstrip(".") for n in names}


def stages_of(modules: set[str]) -> set[str]:
    """The stages of vlink modules (``vlink.data.render`` -> ``data``; the core -> ``vlink``)."""
    stages = set()
    for n in modules:
        parts = n.split(".")
        if parts[0] == "vlink":
            stages.add(parts[1] if len(parts) > 1 and parts[1] in ORDER else "vlink")
    return stages


def imported_stages(path: Path) -> set[str]:
    rel = path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else path.name
    return stages_of(referenced_modules(path.read_text(encoding="utf-8"), rel))


def back_edges(stage: str, root: Path = ROOT) -> list[str]:
    """``"<file> imports vlink.<later stage>"`` for each import of ``stage``'s folder
    against the flow."""
    allowed = set(ORDER[: ORDER.index(stage) + 1])
    bad = []
    for path in sorted((root / FOLDER[stage]).rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        found = stages_of(referenced_modules(path.read_text(encoding="utf-8"), rel))
        bad += [f"{rel} imports vlink.{s}" for s in sorted(found - allowed)]
    return bad


@pytest.mark.parametrize("stage", ORDER)
def test_imports_flow_one_way(stage):
    bad = back_edges(stage)
    assert not bad, "imports against the flow:\n" + "\n".join(bad)


PLANTED = {
    "import": "from vlink.runtime.pipeline import Pipeline\n",
    "import_module": "import importlib\nm = importlib.import_module('vlink.runtime.pipeline')\n",
    "from importlib": "from importlib import import_module\nm = import_module('vlink.study')\n",
    "__import__": "m = __import__('vlink.runtime.perception')\n",
    "f-string": "import importlib\nm = importlib.import_module(f'vlink.runtime.{name}')\n",
    "lazy table": "from vlink.lazy import lazy_exports\n"
    "__getattr__, __dir__, __all__ = lazy_exports(__name__, {'P': 'vlink.runtime.pipeline:P'})\n",
    "lazy table by name": "_EXPORTS = {'Scene': 'vlink.study.scene', 'x': 'vlink.controller.x'}\n",
}


@pytest.mark.parametrize("kind", PLANTED)
def test_a_planted_back_edge_fails_the_check(kind, tmp_path):
    """A controller module reaching into a later stage, each way a module can be loaded:
    the check run on a copy of the tree with it planted names it; the same tree without
    it passes."""
    shutil.copytree(ROOT / "controller", tmp_path / "controller")
    assert back_edges("controller", tmp_path) == []
    (tmp_path / "controller" / "planted.py").write_text(PLANTED[kind], encoding="utf-8")
    bad = back_edges("controller", tmp_path)
    assert bad and all(b.startswith("controller/planted.py imports vlink.") for b in bad), bad


def test_module_strings_that_are_not_loaded_are_no_edge():
    """Docstrings, messages and the core's job tables name later stages without an edge."""
    src = '"""see vlink.study.scene"""\nMSG = "run vlink.runtime.pipeline"\nD = {"k": "text"}\n'
    assert referenced_modules(src) == set()
    jobs = 'JOBS = {"run": ("vlink.study.run_job", "help")}\n'
    assert referenced_modules(jobs, "vlink/cli.py") == set()
    assert referenced_modules(jobs, "vlink/other.py") == {"vlink.study.run_job"}
    assert back_edges("vlink") == []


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


def test_the_root_package_states_this_order():
    """vlink/__init__.py's docstring names the stages in ORDER's order."""
    import re as re_

    import vlink

    named = re_.findall(r"``vlink\.(\w+)``", vlink.__doc__)
    assert [s for s in named if s in ORDER] == ORDER[1:], named
