"""sm-launch: start the sensorimotor graph as separate OS processes, watch it, stop it cleanly.

The run is described by a YAML config (the embedded default, ``--config FILE``, then
command-line overrides). Each node's parameters (derived from the run's flags < the config's
``parameters`` < the user's ``--params-file`` < ``-p``) are written to
``<run>/params/<node>.yaml`` and each node runs as ``python -m <module> --ros-args
--params-file <that file> [-r __ns:=/NS] [-r FROM:=TO ...]`` in its own process and session, in a
private ROS domain (or the exported ``ROS_DOMAIN_ID``) with localhost discovery unless told
otherwise; ``<run>/params/commands.sh`` restarts a node from these files. The launcher itself is an observer (an rclpy node of its own): it shows
progress, detects a failed node (naming it) and stops the rest, and at the end writes
``summary.json``, ``metrics.csv`` and PNG plots in the run directory beside the bag.
"""
from __future__ import annotations

from .observer import Observed  # noqa: F401 - names tests and tools use
from .params import NODE_MODULES, NODE_NAMES, START_ORDER  # noqa: F401
from .processes import await_final_counters, stop_all  # noqa: F401
from .run import main

__all__ = ["main"]
