"""The nodes' params files and command lines: each ``--params-file`` merged by rcl's rules
(``node``, ``/**/node`` or ``/**`` keys, values under ``ros__parameters``; ``-p`` wins), and each
node's parameters (:meth:`.config.LaunchConfig.node_parameters`) written as a ROS 2 params file,
with the remaps and namespace the node is started with."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import yaml

from sm_msgs_py import graph

from .config import NODE_MODULES, LaunchConfig

# Derived from the graph's one node table (sm_msgs_py/graph.py).
START_ORDER = tuple(n.key for n in graph.NODES)
NODE_NAMES = {n.key: n.ros_name for n in graph.NODES}
ROBOT_NODES = list(graph.ROBOT_NODES)


def _key_matches(key: str, fqn: str) -> bool:
    """Whether a params-file key (``/**``, ``/**/sm_learner``, ``sm_learner``, ``/ns/sm_learner``)
    names the node ``fqn``, with rcl's wildcards (``**``: any tokens, ``*``: one token)."""
    def match(k: list[str], n: list[str]) -> bool:
        if not k:
            return not n
        if k[0] == "**":
            return any(match(k[1:], n[i:]) for i in range(len(n) + 1))
        return bool(n) and k[0] in ("*", n[0]) and match(k[1:], n[1:])
    return match([t for t in key.split("/") if t], [t for t in fqn.split("/") if t])


def merge_params_file(parameters: dict[str, dict[str, Any]], path: str, namespace: str = "/") -> list[str]:
    """Merge a ROS 2 params YAML into the per-node parameters (later files win); returns why its
    node-specific entries name parameters their node does not declare (``/**``-like entries go to
    every node, and each takes what it declares)."""
    from sm_msgs_py import parameters as declared
    try:
        with open(path) as fh:
            data = yaml.safe_load(fh) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise SystemExit(f"--params-file {path}: {exc}") from None
    if not isinstance(data, dict):
        raise SystemExit(f"--params-file {path}: expected a mapping of node names, got {type(data).__name__}")
    matched = False
    problems: list[str] = []
    for key, body in data.items():
        values = (body or {}).get("ros__parameters") if isinstance(body, dict) else None
        if not isinstance(values, dict):
            raise SystemExit(f"--params-file {path}: entry {key!r} has no 'ros__parameters' mapping")
        for short, name in NODE_NAMES.items():
            if any(_key_matches(str(key), ns + name) for ns in ("/", f"{namespace.rstrip('/')}/")):
                parameters.setdefault(short, {}).update(values)
                matched = True
                if "*" not in str(key):
                    problems += [f"--params-file {path}: {why}" for why in
                                 (declared.unknown(short, v) for v in values) if why]
    if not matched:
        raise SystemExit(f"--params-file {path}: no entry names a node of the graph "
                         f"({', '.join(NODE_NAMES.values())})")
    return problems


def write_params_file(name: str, params: dict[str, Any], params_dir: Path) -> Path:
    """``<run>/params/<name>.yaml`` in ROS 2's params-file form, for any namespace (``/**/node``)."""
    params_dir.mkdir(parents=True, exist_ok=True)
    path = params_dir / f"{name}.yaml"
    body = {f"/**/{NODE_NAMES[name]}": {"ros__parameters": {k: (list(v) if isinstance(v, tuple) else v)
                                                            for k, v in params.items()}}}
    path.write_text(f"# {name}: the parameters sm-launch gave this node; restart it with params/commands.sh\n"
                    + yaml.safe_dump(body, sort_keys=False, default_flow_style=False))
    return path


def ros_args(params_file: Path, namespace: str = "/", remaps: list[str] | None = None) -> list[str]:
    out = ["--ros-args", "--params-file", str(params_file)]
    if namespace != "/":
        out += ["-r", f"__ns:={namespace}"]
    for rule in remaps or []:
        out += ["-r", rule]
    return out


def node_command(name: str, config: LaunchConfig) -> list[str]:
    """The command line of one node: its module, its params file, namespace and remaps."""
    params_file = write_params_file(name, config.node_parameters()[name], config.run_dir / "params")
    return [sys.executable, "-m", NODE_MODULES[name], *ros_args(params_file, config.namespace, config.remaps.get(name))]


def write_commands(config: LaunchConfig, domain: int) -> Path:
    """``<run>/params/commands.sh``: the environment and one command line per node, to restart
    any of them by hand from the run's own files."""
    import shlex
    lines = ["#!/bin/sh", "# the node commands of this run (start the recorder first, the explorer last)",
             f"export ROS_DOMAIN_ID={domain} ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')}"]
    for name in START_ORDER:
        if name in config.nodes:
            lines.append(shlex.join(node_command(name, config)) + " &")
    lines.append("wait")
    path = config.run_dir / "params" / "commands.sh"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def remapped_topics(config: LaunchConfig) -> set[str]:
    """Absolute names some node's ``-r FROM:=TO`` moves away: where that data goes is the user's
    choice, so the launcher cannot count its readers."""
    from sm_msgs_py import topics
    out: set[str] = set()
    for rules in config.remaps.values():
        for rule in rules:
            src = rule.split(":=", 1)[0]
            if not src.startswith("__"):
                out.add(topics.resolve(src, config.namespace))
    return out


def drop_remapped(need: dict[str, int], publishers: dict, config: LaunchConfig) -> tuple[dict, dict]:
    """The readiness conditions without those on remapped topics (see :func:`remapped_topics`)."""
    from sm_msgs_py import topics
    gone = remapped_topics(config)
    if not gone:
        return need, publishers
    ns = config.namespace
    return ({t: n for t, n in need.items() if topics.resolve(t, ns) not in gone},
            {k: n for k, n in publishers.items() if k[1] not in gone})
