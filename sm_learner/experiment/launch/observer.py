"""The launcher's own rclpy node: it watches metrics, learner status and every node's
/diagnostics, knows when the graph is ready, and writes the progress line."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from sm_msgs_py import graph

from .. import checks as launch_checks

if TYPE_CHECKING:
    from .config import LaunchConfig


@dataclass
class Observed:
    metrics: list[dict[str, float]] = field(default_factory=list)
    learner: dict[str, float] = field(default_factory=dict)
    diagnostics: dict[str, dict[str, float]] = field(default_factory=dict)
    waiting: dict[str, str] = field(default_factory=dict)  # what each node says it waits for
    fatal: dict[str, str] = field(default_factory=dict)    # why a node stopped the run (its final counters)
    # remote nodes' counters as they were when the recorder was asked to stop: what they published
    # later (a remote learner's 1 Hz diagnostics go on) cannot be in the bag
    at_recorder_stop: dict[str, dict[str, float]] = field(default_factory=dict)
    encoding: Any = None
    positions: Any = None


def make_observer(observed: Observed, namespace: str = "/"):
    """The launcher's own rclpy node (in the run's namespace): it watches metrics, status and diagnostics."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float32MultiArray

    from sm_msgs_py import codecs, topics
    from sm_msgs_py.errors import ContractError

    node = rclpy.create_node(graph.LAUNCHER, namespace=namespace)

    def safe(fn):
        def cb(msg):
            try:
                fn(msg)
            except ContractError as exc:
                node.get_logger().warning(f"ignored a malformed message: {exc}")
        return cb

    def on_diag(msg):
        for status in msg.status:
            values = {}
            for kv in status.values:
                try:
                    values[kv.key] = float(kv.value)
                except ValueError:
                    pass
            observed.diagnostics[status.name] = values
            if values.get("final") == 1.0:
                if status.message:
                    observed.fatal[status.name] = status.message
                observed.waiting[status.name] = ""
            else:
                observed.waiting[status.name] = status.message if status.name != "sm_recorder" else ""

    node.create_subscription(DiagnosticArray, topics.METRICS.name,
                             safe(lambda m: observed.metrics.append({**codecs.decode_metrics(m), "_received": time.time()})),
                             topics.METRICS.qos)
    node.create_subscription(DiagnosticArray, topics.LEARNER_STATUS.name,
                             safe(lambda m: observed.learner.update(codecs.decode_metrics(m))),
                             topics.LEARNER_STATUS.subscription_qos())
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, safe(on_diag), topics.DIAGNOSTICS.qos)
    node.create_subscription(Float32MultiArray, topics.ENCODING.name,
                             safe(lambda m: setattr(observed, "encoding", codecs.decode_matrix(m, "probe", "encoding"))),
                             topics.ENCODING.subscription_qos())
    node.create_subscription(Float32MultiArray, topics.PROBE_POSITION.name,
                             safe(lambda m: setattr(observed, "positions",
                                                    codecs.decode_matrix(m, "probe", "position"))), topics.LATCHED_QOS)
    return node


def _observed_topics() -> set[str]:
    from sm_msgs_py import topics
    return {topics.ENCODING.name, topics.LEARNER_STATUS.name}


def readiness(nodes: list[str]) -> dict[str, int]:
    """Subscriber counts that must be matched before the explorer may start (volatile
    streams are lost on subscribers that join late)."""
    from sm_msgs_py import topics
    need: dict[str, int] = {}
    def add(topic: str, *who: str) -> None:
        n = sum(1 for w in who if w in nodes)
        if n:
            need[topic] = n
    add(topics.MOTOR_COMMAND_BATCH.name, "simulator")
    add(topics.TRANSITIONS.name, "learner", "recorder")
    add(topics.ENCODING.name, "evaluator", "recorder")
    add(topics.LEARNER_STATUS.name, "evaluator", "recorder")
    if "simulator" in nodes:  # the robot bridge publishes no sm/sensation (the arm's own topic is recorded)
        add(topics.SENSATION.name, "recorder")
    for topic in _observed_topics() & set(need):  # the launcher's own observer subscribes there too
        need[topic] += 1
    return need


def _fmt(x: float | None, spec: str = ".4f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def source_counters(obs: Observed) -> dict[str, float]:
    """The transition source's counters: the simulator's, or the robot bridge's."""
    return obs.diagnostics.get("sm_simulator") or obs.diagnostics.get("sm_robot") or {}


def q_unavailable(config: LaunchConfig) -> bool:
    """A robot without a ground-truth source: the evaluator cannot compute Q_p, Q_h."""
    return bool(config.robot) and not config.ground_truth


def progress_line(config: LaunchConfig, obs: Observed, elapsed: float) -> str:
    sim = source_counters(obs)
    last = obs.metrics[-1] if obs.metrics else {}
    return (f"[sm-launch] {elapsed:6.0f}s  transitions {int(sim.get('valid', 0))}/{config.transitions}"
            f" (discarded {int(sim.get('discarded', 0))})  step {int(obs.learner.get('step', 0))}/{config.steps}"
            f"  loss {_fmt(obs.learner.get('loss'), '.4g')}  Q_p {_fmt(last.get('Q_p'))}  Q_h {_fmt(last.get('Q_h'))}")


def graph_unready(observer, obs: Observed, need: dict[str, int], publishers: dict) -> dict[str, Any]:
    """Subscriptions not yet seen on the graph, and publishers (as the nodes report) not yet matched."""
    missing: dict[str, Any] = {t: n for t, n in need.items() if observer.count_subscribers(t) < n}
    missing.update(launch_checks.unmatched(publishers, obs.diagnostics))
    return missing


def await_remote_learner(config: LaunchConfig, obs: Observed, idle, timeout: float = 10.0) -> None:
    """A learner on another machine is not stopped from here: give its counters a moment to show
    the simulator's last batches (flushed while this side stopped) before the checks compare them."""
    if "learner" not in config.remote_nodes or "simulator" not in config.nodes:
        return
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        published = obs.diagnostics.get("sm_simulator", {}).get("published", 0)
        if obs.diagnostics.get("sm_learner", {}).get("received", -1) >= published:
            return
        idle()
