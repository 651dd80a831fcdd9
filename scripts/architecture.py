#!/usr/bin/env python3
"""Regenerate the parts of README.md and docs/architecture.md that are drawn from the code: the
graph's data flow (from sm_msgs_py.graph), the node and topic tables, and the layers with the
imports the code actually makes; and sm_msgs_py/node_parameters.json, every node's declared
parameters (the launcher refuses a -p its node does not declare).

    python scripts/architecture.py          # rewrite the generated blocks in place
    python scripts/architecture.py --check  # exit 1 when a block is stale (the test suite runs this)

A block sits between ``<!-- generated: NAME -->`` and ``<!-- end generated: NAME -->``.
"""
from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sm_msgs_py import graph, topics  # noqa: E402

PACKAGES = ("sm_msgs_py", "sm_sim", "sm_learner")
# What the data-flow picture leaves out: everyone's counters, and the nodes that read every topic.
FLOW_SKIP_TOPICS = (topics.DIAGNOSTICS,)
FLOW_SKIP_NODES = {"recorder", "foxglove"}


def dataflow_mermaid() -> str:
    """From command to metric: every topic edge between the graph's nodes, from the node table."""
    keys = [n.key for n in graph.NODES if n.key not in FLOW_SKIP_NODES]
    lines = ["```mermaid", "flowchart LR"]
    for k in keys:
        lines.append(f"  {k}[\"{graph.ros_name(k)}\"]")
    lines.append("  launcher([\"sm-launch observer\"])")
    for t in topics.ALL_TOPICS:
        if t in FLOW_SKIP_TOPICS:
            continue
        readers = [k for k in graph.subscribers_of(t) if k in keys or k == "launcher"]
        for pub in graph.publishers_of(t):
            if pub not in keys:
                continue
            for sub in readers:
                style = "-.->" if t.ground_truth else "-->"
                lines.append(f"  {pub} {style}|{t.absolute}| {sub}")
    lines.append("```")
    lines.append("")
    lines.append("Dotted: ground truth (never read by the learner). Not drawn: `sm_recorder` and `sm_foxglove` "
                 "read every topic; every node publishes `/diagnostics`. The robot bridge (`sm_robot`) stands in "
                 "for the simulator with a real arm: its inputs are the arm's own topics (see README, "
                 "\"Connect your arm\").")
    return "\n".join(lines)


LAYERS = ("nodes", "ros", "experiment")


def _layer_of(module: str) -> tuple[str, str] | None:
    """('sm_sim', 'ros') for sm_sim.ros.robot_bag; None outside the project."""
    parts = module.split(".")
    if parts[0] not in PACKAGES:
        return None
    return parts[0], next((name for name in parts[1:] if name in LAYERS), "core")


def _imported_modules(path: Path, module: str) -> set[str]:
    """The absolute names of every module ``path`` imports (relative imports resolved)."""
    out: set[str] = set()
    package = module.split(".")[:-1] if path.name != "__init__.py" else module.split(".")
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package[: len(package) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)   # ``from . import codecs``
    return out


def _package_imports() -> dict[tuple[str, str], set[tuple[str, str]]]:
    """(package, layer) -> the other (package, layer)s its modules import, read from the source:
    shell-to-shell imports included, as they are."""
    out: dict[tuple[str, str], set[tuple[str, str]]] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            here = _layer_of(module)
            seen = out.setdefault(here, set())
            for name in _imported_modules(path, module):
                there = _layer_of(name)
                if there is not None and there != here and (there[0] != pkg or there[1] != "core" or
                                                            here[1] != "core"):
                    seen.add(there)
    return out


def layers_mermaid() -> str:
    """Packages and their layers, an arrow for every import between layers the code makes (so a
    wrong-way import would show here, and tests/test_layering.py fails on it)."""
    imports = _package_imports()
    ids = {(p, layer): f"{p}_{layer}" for p, layer in imports}
    lines = ["```mermaid", "flowchart BT"]
    for pkg in PACKAGES:
        lines.append(f"  subgraph {pkg}")
        for (p, layer), ident in ids.items():
            if p == pkg:
                lines.append(f"    {ident}[\"{pkg}/{'' if layer == 'core' else layer + '/'}\"]")
        lines.append("  end")
    for source, targets in sorted(imports.items()):
        for target in sorted(targets):
            if target in ids:
                lines.append(f"  {ids[source]} --> {ids[target]}")
    lines.append("```")
    return "\n".join(lines)


BLOCKS = {
    "README.md": {"nodes": graph.node_markdown_table, "topics": topics.markdown_table},
    "docs/architecture.md": {"layers": layers_mermaid, "dataflow": dataflow_mermaid, "nodes": graph.node_markdown_table},
}


def node_parameters_json() -> str:
    """Every node's ``param()`` declarations (sm_msgs_py/node_parameters.json, read by the launcher),
    drawn from the nodes themselves, each built in a fresh interpreter (as --help builds it)."""
    import json
    import subprocess
    code = (
        "import importlib, inspect, json, sys\n"
        "from sm_msgs_py.node import SmNode, _type_name\nfrom sm_msgs_py.node_help import declared_parameters\n"
        "mod = importlib.import_module(sys.argv[1])\n"
        "cls = next(c for _, c in inspect.getmembers(mod, inspect.isclass) if issubclass(c, SmNode) and c is not SmNode"
        " and c.__module__ == mod.__name__)\n"
        "specs, note = declared_parameters(cls)\n"
        "print(json.dumps({s.name: {'default': s.default, 'type': _type_name(s.default), 'description': d}"
        " for s, d in specs}))\n")
    out = {}
    procs = {node.key: subprocess.Popen([sys.executable, "-c", code, node.module], cwd=ROOT, stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True) for node in graph.NODES}
    for key, p in procs.items():           # all at once: each is mostly an interpreter's imports
        stdout, stderr = p.communicate(timeout=300)
        if p.returncode != 0:
            raise SystemExit(f"parameters of {key}: {stderr[-2000:]}")
        out[key] = json.loads(stdout.strip().splitlines()[-1])
    return json.dumps(out, indent=1, sort_keys=True) + "\n"


FILES = {"sm_msgs_py/node_parameters.json": node_parameters_json}


def render(text: str, blocks: dict) -> str:
    for name, fn in blocks.items():
        pattern = re.compile(rf"(<!-- generated: {name} -->\n)(?:.*?\n)?(<!-- end generated: {name} -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"no generated block {name!r} (<!-- generated: {name} --> ... <!-- end generated: {name} -->)")
        text = pattern.sub(lambda m: m.group(1) + fn() + "\n" + m.group(2), text)
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 when a generated block is stale; write nothing")
    args = ap.parse_args(argv)
    stale = []
    for rel, blocks in BLOCKS.items():
        path = ROOT / rel
        old = path.read_text()
        new = render(old, blocks)
        if new != old:
            stale.append(rel)
            if not args.check:
                path.write_text(new)
    for rel, fn in FILES.items():
        path = ROOT / rel
        new = fn()
        if not path.exists() or path.read_text() != new:
            stale.append(rel)
            if not args.check:
                path.write_text(new)
    if args.check and stale:
        print(f"stale generated blocks in {', '.join(stale)}: run python scripts/architecture.py", file=sys.stderr)
        return 1
    print("updated: " + ", ".join(stale) if stale else "generated blocks are current")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
