"""Shared by the test publisher processes: wait for subscribers, then serve until a signal."""
import time

import rclpy
from rclpy.executors import ExternalShutdownException


def wait_matched(node, publishers, timeout: float = 60.0) -> None:
    """Spin until every publisher has a subscriber (or the timeout passes)."""
    deadline = time.monotonic() + timeout
    while any(p.get_subscription_count() == 0 for p in publishers) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)


def serve_until_signal(node) -> None:
    """Spin until SIGINT/SIGTERM, then shut down cleanly."""
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
