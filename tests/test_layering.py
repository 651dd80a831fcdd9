"""Pure cores, thin shells, imports one way: sm_msgs_py <- sm_sim <- sm_learner.

The learning core (sm_learner outside nodes/ and experiment/) imports neither sm_sim, sm_msgs_py
nor rclpy; the simulation core (sm_sim outside nodes/ and ros/) imports neither sm_msgs_py nor rclpy. The
contract (sm_msgs_py) imports neither sm_sim nor sm_learner, and sm_sim never imports sm_learner.
Only sm_learner/experiment/ (launcher, replay, reproduce) joins world and method; sm_learner's
nodes speak the wire, not the world. Every file in a nodes/ folder is one node.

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


SHELLS = ("nodes", "experiment", "ros")     # ros/: sm_sim's ROS glue that is not a node (robot_io, robot_bag)
# every module of a package (shells included) may not import these
ONE_WAY = {"sm_msgs_py": ("sm_sim", "sm_learner"), "sm_sim": ("sm_learner",)}


def core_modules(package: str) -> list[Path]:
    base = ROOT / package
    return sorted(p for p in base.rglob("*.py") if not set(SHELLS) & set(p.relative_to(base).parts))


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


@pytest.mark.parametrize("package", sorted(ONE_WAY))
def test_imports_run_one_way(package):
    bad = {str(p.relative_to(ROOT)): sorted(imported_roots(p) & set(ONE_WAY[package]))
           for p in sorted((ROOT / package).rglob("*.py"))}
    bad = {k: v for k, v in bad.items() if v}
    assert not bad, f"imports against the one-way rule (sm_msgs_py <- sm_sim <- sm_learner): {bad}"


def test_only_experiment_joins_world_and_method():
    """sm_learner's nodes (learner, evaluator) know the wire, not the world."""
    nodes = sorted((ROOT / "sm_learner" / "nodes").glob("*.py"))
    assert nodes
    bad = {str(p.relative_to(ROOT)): "sm_sim" for p in nodes if "sm_sim" in imported_roots(p)}
    assert not bad, bad
    joins = [p for p in (ROOT / "sm_learner" / "experiment").glob("*.py") if "sm_sim" in imported_roots(p)]
    assert joins, "experiment/ is where world and method meet; nothing there imports sm_sim?"


def node_files() -> list[Path]:
    return sorted(p for pkg in ("sm_msgs_py", "sm_sim", "sm_learner") for p in (ROOT / pkg).rglob("nodes/*.py")
                  if p.name != "__init__.py")


@pytest.mark.parametrize("path", node_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_file_in_a_nodes_folder_is_one_node(path):
    """One SmNode subclass and its ``main``; other classes (cores: flow control, samplers, codecs)
    live outside nodes/."""
    tree = ast.parse(path.read_text())
    classes = [n for n in tree.body if isinstance(n, ast.ClassDef)]
    nodes = [c for c in classes if any(getattr(b, "id", getattr(b, "attr", "")) == "SmNode" for b in c.bases)]
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert len(nodes) == 1, f"{path.name}: {len(nodes)} SmNode subclasses among {[c.name for c in classes]}"
    assert "main" in functions, f"{path.name}: no main()"
    others = [c.name for c in classes if c not in nodes and not c.name.startswith("_")]
    assert others == [], f"{path.name}: classes besides the node belong in a core module: {others}"


def test_the_graph_is_described_once():
    """Each node module takes its ROS name from sm_msgs_py.graph's one table (no second
    spelling), the table names real modules, and the console scripts run them."""
    from sm_msgs_py import graph

    scripts = (ROOT / "pyproject.toml").read_text()
    for spec in graph.NODES:
        path = ROOT / (spec.module.replace(".", "/") + ".py")
        assert path.is_file(), spec
        text = path.read_text()
        assert f'graph.ros_name("{spec.key}")' in text, f"{path}: takes its ROS name from elsewhere"
        assert f'"{spec.ros_name}"' not in text, f"{path}: spells its ROS name itself"
        assert f'{spec.script} = "{spec.module}:main"' in scripts, spec


def test_generated_docs_are_current():
    """README's node and topic tables and docs/architecture.md's pictures are drawn from the code."""
    r = subprocess.run([sys.executable, "scripts/architecture.py", "--check"], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
