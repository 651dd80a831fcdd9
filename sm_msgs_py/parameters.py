"""Every node's declared parameters, in one table: ``node_parameters.json`` beside this module.

The nodes' own ``param()`` declarations are the truth; the table is drawn from them by
``python scripts/architecture.py`` (the suite fails when it is stale), so the launcher can refuse
a ``-p NODE.NAME=VALUE`` whose NAME the node does not declare, naming the closest declared names,
before anything starts (before, ``-p learner.warmpu=300`` ran with the default warm-up and wrote
``warmpu: 300`` into the run's params file as if it were a setting), and its checks read the
nodes' defaults instead of restating them. Pure: json only.
"""
from __future__ import annotations

import difflib
import json
from functools import lru_cache
from pathlib import Path
from typing import Any

TABLE = Path(__file__).with_name("node_parameters.json")
# declared by rclpy itself on every node
ROS_PARAMETERS = ("use_sim_time",)


@lru_cache(maxsize=1)
def table() -> dict[str, dict[str, dict[str, Any]]]:
    """{node key: {parameter: {"default", "type", "description"}}}."""
    return json.loads(TABLE.read_text())


def default(node: str, name: str) -> Any:
    """A node's declared default for ``name`` (KeyError naming both when it declares none)."""
    try:
        return table()[node][name]["default"]
    except KeyError:
        raise KeyError(f"{node}.{name}: not a declared parameter") from None


def unknown(node: str, name: str) -> str:
    """'' when ``node`` declares ``name``; else why not, with the closest declared names."""
    declared = table().get(node)
    if declared is None or name in declared or name in ROS_PARAMETERS:
        return ""
    close = difflib.get_close_matches(name, list(declared), n=3, cutoff=0.6)
    hint = f"did you mean {' or '.join(close)}?" if close else f"it declares: {', '.join(sorted(declared))}"
    return f"{node}.{name}: not a parameter of the {node} node ({hint})"
