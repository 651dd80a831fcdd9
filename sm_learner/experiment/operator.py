"""What the operator does to a running robot run: resume an explorer that paused.

The explorer pauses when the arm stops following its commands (an inactive controller, a
protective stop, a stopped robot program) and never resumes by itself. Resuming is an explicit
call of its ``~/resume`` service (std_srvs/Trigger): ``sm-launch --resume`` from another shell
(same ROS domain and namespace as the run), or ``resume`` typed into the launcher's own console.
"""
from __future__ import annotations

import select
import sys
import time
from typing import Any, Callable

from sm_msgs_py import graph


def resume_service(namespace: str = "/") -> str:
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{graph.ros_name('explorer')}/resume"


def call_resume(namespace: str = "/", timeout: float = 10.0) -> tuple[bool, str]:
    """Ask the run's explorer to resume (rclpy initialised by the caller): (accepted, its answer)."""
    import rclpy
    from std_srvs.srv import Trigger

    node = rclpy.create_node("sm_resume")
    try:
        client = node.create_client(Trigger, resume_service(namespace))
        if not client.wait_for_service(timeout_sec=timeout):
            return False, (f"no explorer answers {resume_service(namespace)} within {timeout:g} s: is the run on "
                           "this ROS domain and namespace (--domain-id, --namespace, ROS_DOMAIN_ID)?")
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        if not future.done():
            return False, f"{resume_service(namespace)} did not answer within {timeout:g} s"
        result = future.result()
        return bool(result.success), str(result.message)
    finally:
        node.destroy_node()


class Console:
    """Lines typed into the launcher's terminal (only when it is one): ``resume`` calls the
    explorer's service through the launcher's own node; anything else gets the list of commands."""

    def __init__(self, node: Any, namespace: str, say: Callable[[str], None]) -> None:
        self.node, self.namespace, self.say = node, namespace, say
        self.enabled = sys.stdin is not None and sys.stdin.isatty()
        self._client = None
        self._future = None

    def poll(self) -> None:
        if self._future is not None and self._future.done():
            r = self._future.result()
            self.say(f"resume: {'accepted' if r.success else 'refused'}: {r.message}")
            self._future = None
        if not self.enabled or not select.select([sys.stdin], [], [], 0)[0]:
            return
        line = sys.stdin.readline().strip().lower()
        if not line:
            return
        if line != "resume":
            self.say(f"unknown command {line!r}: type 'resume' (and Enter) to resume a paused explorer")
            return
        from std_srvs.srv import Trigger
        if self._client is None:
            self._client = self.node.create_client(Trigger, resume_service(self.namespace))
        if not self._client.service_is_ready():
            self.say(f"resume: no explorer answers {resume_service(self.namespace)} (not a robot run?)")
            return
        self._future = self._client.call_async(Trigger.Request())
