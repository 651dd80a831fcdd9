"""A node's --help and its declared parameters, read without starting it on a graph.

``declared_parameters`` builds the node with discovery off and ``param()`` declaring nothing: what
``--help`` prints and what the parameter table (:mod:`sm_msgs_py.parameters`) is generated from.
"""
from __future__ import annotations

import os
from typing import Callable

import rclpy
from rclpy.signals import SignalHandlerOptions

from .node import ParamSpec, SmNode, _type_name


def declared_parameters(node_factory: Callable[[], SmNode]) -> tuple[list[tuple[ParamSpec, str]], str]:
    """The node's ``param()`` declarations (spec, description), from building it with discovery
    off and ``param()`` declaring nothing, never spun, and destroyed; and a note when it could not
    be built whole. What ``--help`` prints and what the parameter table
    (:mod:`sm_msgs_py.parameters`) is generated from."""
    saved = {k: os.environ.get(k) for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS")}
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"   # nothing of it reaches another process
    os.environ.pop("ROS_STATIC_PEERS", None)
    SmNode.help_only = specs = []
    note = ""
    rclpy.init(args=["help"], signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = node_factory()
        for extra in node.extra_nodes:
            extra.destroy_node()
        node.destroy_node()
    except Exception as exc:  # noqa: BLE001 - a node that needs more settings to start
        note = f"(it needs more settings to start: {exc})"
    finally:
        rclpy.try_shutdown()
        SmNode.help_only = None
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return specs, note


def print_help(node_factory: Callable[[], SmNode], prog: str = "") -> int:
    """``--help``/``-h``: the node's purpose (its module's docstring) and its parameters (name, type,
    default, range, description) from the same ``param()`` declarations the node makes."""
    import importlib
    mod = importlib.import_module(getattr(node_factory, "__module__", "__main__"))
    specs, note = declared_parameters(node_factory)
    name = os.path.basename(prog) if prog else getattr(node_factory, "__name__", "node")
    print(f"usage: {name} [-h] [--ros-args -p NAME:=VALUE ...]\n\n{(mod.__doc__ or '').strip()}\n\nparameters:")
    for spec, description in specs:
        bounds = spec.bounds_text()
        print(f"  {spec.name} ({_type_name(spec.default)}, default {spec.default!r}"
              f"{', ' + bounds if bounds else ''}): {description}")
    if note:
        print(note)
    return 0
