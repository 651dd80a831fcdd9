"""The nodes as OS processes: started (each in its own session, the stop signals held back until
its handlers are in), stopped stage by stage, and a failed one reported with its reason whole."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from sm_msgs_py import graph, ros_env, signals

from .params import NODE_NAMES, node_command

if TYPE_CHECKING:
    from .config import LaunchConfig
    from .observer import Observed


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    log: Path
    expected_exit: bool = False  # the explorer ends by itself when its target is reached

    def tail(self, n: int = 15) -> str:
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


def start_node(name: str, config: LaunchConfig, env: dict[str, str]) -> Proc:
    """Start one node process. No ``preexec_fn`` (Python code between fork and exec can deadlock
    on the launcher's DDS threads): the node binds itself to this process (``SM_PARENT_PID``,
    :func:`sm_msgs_py.ros_env.bind_to_parent`) before it initialises rclpy."""
    log = config.run_dir / "logs" / f"{name}.log"
    cmd = node_command(name, config)
    handle = open(log, "wb")
    with signals.spawn_blocked():  # a stop sent while the node imports waits for its handlers
        popen = subprocess.Popen(cmd, env={**env, ros_env.PARENT_PID_VAR: str(os.getpid())}, stdout=handle,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    handle.close()
    params = config.node_parameters()[name]
    ends_itself = name == "explorer" or (name == "learner" and bool(params.get("exit_when_done")))
    return Proc(name, popen, log, expected_exit=ends_itself)


HURRY_GRACE_S = 3.0


def stop_all(procs: list[Proc], grace: float = 15.0, idle=None, hurried=lambda: False,
             before_stage=lambda stage: None) -> None:
    """SIGINT the nodes stage by stage, upstream first (the explorer, then the simulator, which
    publishes its last partial batch, then learner and evaluator, the recorder last, so it keeps
    the final messages); SIGKILL any that outlive ``grace``. ``idle()`` runs while waiting (the
    observer takes the nodes' final counters). Once ``hurried()`` (the user signalled again during
    the stop) each stage's nodes get a second SIGINT (they cut their waits short) and at most
    ``HURRY_GRACE_S``; the order stays, so the recorder still closes its bag last."""
    stages = graph.stop_stages()
    for stage in stages:
        before_stage(stage)
        group = [p for p in procs if p.name in stage and p.popen.poll() is None]
        for p in group:
            p.popen.send_signal(signal.SIGINT)
        deadline = time.monotonic() + grace
        hurry_sent = False
        while idle is not None and any(p.popen.poll() is None for p in group) and time.monotonic() < deadline:
            if hurried() and not hurry_sent:
                hurry_sent = True
                deadline = min(deadline, time.monotonic() + HURRY_GRACE_S)
                for p in group:
                    if p.popen.poll() is None:
                        p.popen.send_signal(signal.SIGINT)
            idle()
        for p in group:
            try:
                p.popen.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.popen.kill()
                p.popen.wait()


def echo_dry_run(explorer: "Proc", seen: int) -> int:
    """Print the explorer's new ``dry run:`` lines (each command, its duration and peak joint
    velocity) on the console; returns the log offset read so far."""
    try:
        with open(explorer.log, "rb") as f:
            f.seek(seen)
            chunk = f.read()
    except OSError:
        return seen
    end = chunk.rfind(b"\n") + 1
    for line in chunk[:end].decode(errors="replace").splitlines():
        if "dry run" in line:
            print("[sm-launch] " + line.split("]: ", 1)[-1], flush=True)
    return seen + end


FINAL_COUNTERS_WAIT_S = 3.0


def await_final_counters(procs: list[Proc], obs: "Observed", idle, timeout: float = FINAL_COUNTERS_WAIT_S) -> list[str]:
    """Wait (at most ``timeout`` s) until every node that exited has its last counters (``final``
    = 1) in ``obs``: a node that ended on its own (the bridge's fail_after, the explorer at its
    target) published them as it went, and they could still be in flight when the summary was
    written (its section, e.g. the bridge's ``robot``, then came out empty). A node killed by a
    signal sends none and is not waited for. Returns the nodes whose final counters never came."""
    names = [NODE_NAMES.get(p.name) for p in procs if p.popen.returncode is not None and p.popen.returncode >= 0]
    names = [n for n in names if n]
    missing = lambda: [n for n in names if obs.diagnostics.get(n, {}).get("final") != 1.0]  # noqa: E731
    deadline = time.monotonic() + timeout
    while missing() and time.monotonic() < deadline:
        idle()
    return missing()


def wrap(text: str, indent: str = "    ", width: int = 100) -> str:
    """A long reason on several lines, every word kept (never cut to a width)."""
    import textwrap
    return "\n".join(textwrap.wrap(text, width=width, initial_indent=indent, subsequent_indent=indent,
                                    break_long_words=False, break_on_hyphens=False)) or indent


def report_failed_node(p: Proc, obs: Observed, idle) -> None:
    """A node ended the run: wait (at most FINAL_COUNTERS_WAIT_S) for its final counters, which
    carry its reason whole, then show the reason (wrapped, never cut) and the end of its log,
    read only now that the process is gone and its log complete."""
    await_final_counters([p], obs, idle)
    reason = obs.fatal.get(NODE_NAMES.get(p.name, ""), "")
    print(f"[sm-launch] node '{p.name}' exited with code {p.popen.returncode}; stopping the rest."
          + (f" Its reason:\n{wrap(reason)}" if reason else "")
          + f"\n[sm-launch] last lines of {p.log}:\n{p.tail()}", file=sys.stderr, flush=True)
