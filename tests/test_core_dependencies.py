"""Every declared dependency is one that vlink uses, and the ONNX export needs no onnxscript."""

from __future__ import annotations

import ast
import importlib.metadata as md
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: every stage folder that pyproject.toml maps to a package, plus the scripts
_SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
FOLDERS = [*sorted(set(_SETUPTOOLS["package-dir"].values()) - {"models", "configs"}),
           "scripts", "benchmarks"]  # fmt: skip

#: dependencies whose import name the installed metadata does not give
IMPORT_NAMES = {"pin": "pinocchio", "rerun-sdk": "rerun"}
#: dependencies that vlink uses without importing them, and how
USED_UNIMPORTED = {"quadprog": "qpsolvers' solver, chosen by name (controller/whole_arm.py)"}


def _imported() -> set[str]:
    names: set[str] = set()
    for folder in FOLDERS:
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Import):
                    names |= {a.name.split(".")[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    names.add(node.module.split(".")[0])
    return names


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def test_every_declared_dependency_is_imported_or_says_how_it_is_used():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    modules: dict[str, set[str]] = {}
    for module, dists in md.packages_distributions().items():
        for d in dists:
            modules.setdefault(_norm(d), set()).add(module)
    imported = _imported()
    unused = []
    for dep in deps:
        name = re.split(r"[<>=!~ \[;]", dep, maxsplit=1)[0]
        if name in USED_UNIMPORTED:
            continue
        mods = modules.get(_norm(name), set()) | {IMPORT_NAMES.get(name, "")}
        if not mods & imported:
            unused.append(name)
    assert not unused, f"declared but never imported: {unused}"


def test_the_onnx_export_runs_without_onnxscript(tmp_path):
    """torch.onnx.export with dynamo=False (detector/export.py) is TorchScript's exporter:
    onnxscript, which only the dynamo exporter needs, is not a dependency."""
    code = f"""
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in ("onnxscript", "onnx_ir"):
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, Block())
import torch
from vlink.detector.export import export_model
from vlink.detector.model import ModelConfig, PostConfig, build_model
torch.manual_seed(0)
anchors = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, 4.0], [5.0, 5.0]])
model = build_model(ModelConfig(width=0.125, input_size=(128, 96)), 2, anchors).eval()
check = export_model(model, ["a", "b"], (128, 96), PostConfig(), {str(tmp_path / "m.onnx")!r}, [])
print(check.ok)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split()[-1] == "True" and (tmp_path / "m.onnx").stat().st_size > 1000
