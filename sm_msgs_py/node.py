"""What every node of the graph shares: start-up, clean shutdown, parameters, rejections.

Nodes are thin shells; this keeps their shells short and alike:
``run(MyNode)`` configures the ROS environment, spins until SIGINT/SIGTERM or until the node
asks to finish, and shuts down cleanly. :class:`Rejections` counts malformed input and logs
a throttled warning naming the field and value, so a node keeps serving good messages.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from collections import Counter
from typing import Any, Callable, Sequence

from . import ros_env

ros_env.configure(os.environ)

import rclpy  # noqa: E402
from rcl_interfaces.msg import ParameterDescriptor  # noqa: E402
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402

from . import codecs, topics  # noqa: E402
from .errors import ContractError  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402


class Rejections:
    """Counts rejected messages per topic; warns at most once per ``period`` seconds."""

    def __init__(self, node: Node, period: float = 2.0) -> None:
        self.node = node
        self.period = period
        self.counts: Counter[str] = Counter()
        self._last = 0.0
        self._lock = threading.Lock()

    def reject(self, topic: str, error: Exception) -> None:
        with self._lock:
            self.counts[topic] += 1
            now = time.monotonic()
            if now - self._last >= self.period:
                self._last = now
                self.node.get_logger().warning(
                    f"rejected a message on {topic} ({self.counts[topic]} so far): {error}")

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class SmNode(Node):
    """A project node: declared parameters with descriptions, rejection counter, diagnostics."""

    def __init__(self, name: str, diagnostics_period: float = 1.0) -> None:
        super().__init__(name)
        self.rejections = Rejections(self)
        self.finished = threading.Event()
        self.exit_code = 0
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, topics.DIAGNOSTICS.qos)
        if diagnostics_period > 0:
            self.create_timer(diagnostics_period, self.publish_diagnostics)

    def param(self, name: str, default: Any, description: str) -> Any:
        """Declare a parameter with its description and return its value."""
        return self.declare_parameter(name, default, ParameterDescriptor(description=description)).value

    def counters(self) -> dict[str, float]:
        """Node-specific counters; subclasses extend."""
        return {}

    def publish_diagnostics(self) -> None:
        values = {"rejected": self.rejections.total, **self.counters()}
        for topic, n in self.rejections.counts.items():
            values[f"rejected{topic.replace('/', '.')}"] = n
        self._diag_pub.publish(codecs.encode_metrics(values, self.get_name(), stamp_ns=self.now_ns()))

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def guarded(self, topic: str, handler: Callable[[Any], None]) -> Callable[[Any], None]:
        """Wrap a subscription callback: a ContractError rejects and counts, never kills the node."""
        def callback(msg: Any) -> None:
            try:
                handler(msg)
            except ContractError as exc:
                self.rejections.reject(topic, exc)
        return callback

    def finish(self, code: int = 0) -> None:
        """Ask :func:`run` to shut the node down (e.g. the explorer after its last command)."""
        self.exit_code = code
        self.finished.set()

    def close(self) -> None:
        """Release resources before shutdown (threads, files); subclasses extend."""


def run(node_factory: Callable[[], SmNode], args: Sequence[str] | None = None, threads: int = 2) -> int:
    """Init rclpy, spin the node until SIGINT/SIGTERM or ``node.finish()``, shut down cleanly."""
    rclpy.init(args=list(sys.argv if args is None else args))
    node = None
    code = 0
    try:
        node = node_factory()
        executor = MultiThreadedExecutor(num_threads=threads)
        executor.add_node(node)
        while rclpy.ok() and not node.finished.is_set():
            executor.spin_once(timeout_sec=0.1)
        code = node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        code = node.exit_code if node is not None else 0
    finally:
        if node is not None:
            try:
                node.close()
            finally:
                node.destroy_node()
        rclpy.try_shutdown()
    return code
