"""Pure cores, thin shells: which package may import which (the developers' guide's layering rule).

The learning core (sm_learner outside nodes/) imports neither sm_sim, sm_msgs_py nor rclpy; the
simulation core (sm_sim outside nodes/) imports neither sm_msgs_py nor rclpy. What joins world and
method (nodes, replay of bags, the reproduction sweep) lives in a nodes/ shell.

Checked twice: statically (every import statement of every core module, including those inside
functions) and at run time (importing every core module in a fresh interpreter loads none of the
forbidden packages).
"""
from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORES = {
    "sm_learner": ("sm_sim", "sm_msgs_py", "rclpy"),
    "sm_sim": ("sm_msgs_py", "rclpy"),
}


def core_modules(package: str) -> list[Path]:
    base = ROOT / package
    return sorted(p for p in base.rglob("*.py") if "nodes" not in p.relative_to(base).parts)


def imported_roots(path: Path) -> set[str]:
    """Top-level package names that a module imports (absolute imports; relative ones stay inside)."""
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            roots.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None))
              in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant)):
            roots.add(str(node.args[0].value).split(".")[0])
    return roots


@pytest.mark.parametrize("package", sorted(CORES))
def test_core_sources_import_no_shell_package(package):
    assert core_modules(package), f"no core module found under {package}/"
    bad = {str(p.relative_to(ROOT)): sorted(imported_roots(p) & set(CORES[package]))
           for p in core_modules(package)}
    bad = {k: v for k, v in bad.items() if v}
    assert not bad, f"core modules import shell packages: {bad}"


def test_imported_roots_sees_function_level_imports(tmp_path):
    """The static check must not miss an import hidden in a function (it would pass vacuously)."""
    f = tmp_path / "m.py"
    f.write_text("def g():\n    from sm_msgs_py import topics\n    import rclpy.node\n"
                 "    import importlib; importlib.import_module('sm_sim.worlds')\nfrom . import x\n")
    assert imported_roots(f) >= {"sm_msgs_py", "rclpy", "sm_sim"}


@pytest.mark.parametrize("package", sorted(CORES))
def test_importing_every_core_module_loads_no_shell_package(package):
    modules = []
    for p in core_modules(package):
        rel = p.relative_to(ROOT).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        modules.append(".".join(parts))
    code = ("import importlib, json, sys\n"
            f"mods = {modules!r}\n"
            "for m in mods: importlib.import_module(m)\n"
            "print(json.dumps(sorted({k.split('.')[0] for k in sys.modules})))\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    loaded = set(json.loads(r.stdout.strip().splitlines()[-1]))
    assert package in loaded
    assert not loaded & set(CORES[package]), f"importing {package}'s core loaded {sorted(loaded & set(CORES[package]))}"
