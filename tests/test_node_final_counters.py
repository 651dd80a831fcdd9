"""A node its launcher started that stops before the launcher's /diagnostics reader matched it
still delivers its final counters: SmNode.shutdown waits (at most 3 s) for a reader. Before, a
node stopped in its first moments published them to nobody (the bridge's summary section once
came out empty so)."""
from __future__ import annotations

import os
import signal

import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402

from sm_msgs_py import codecs, graph, ros_env, topics  # noqa: E402
from proc_util import reap, start, wait_for  # noqa: E402

pytestmark = pytest.mark.integration


def test_final_counters_reach_a_reader_that_matched_only_after_the_stop(tmp_path):
    log = tmp_path / "simulator.log"
    # the test is the launcher: SM_PARENT_PID is this process
    proc = start(["-m", "sm_sim.nodes.simulator", "--ros-args", "-p", "world:=discrete"], log,
                 {ros_env.PARENT_PID_VAR: str(os.getpid())})
    node = None
    try:
        assert wait_for(lambda: "simulator" in log.read_text() and "INFO" in log.read_text(), 60), log.read_text()
        # the launcher's observer exists (its participant discovered, as a launcher's is) but reads
        # /diagnostics only after the stop: on a loaded machine, starting rclpy after the stop took
        # longer than the node's 3 s wait
        rclpy.init()
        node = rclpy.create_node(graph.LAUNCHER)
        proc.send_signal(signal.SIGINT)          # stopped before anyone listened to /diagnostics
        assert wait_for(lambda: "waiting up to 3 s for the launcher's /diagnostics reader" in log.read_text(), 30), log.read_text()
        finals: list = []

        def on_diag(msg: DiagnosticArray) -> None:
            for status in msg.status:
                if status.name == "sm_simulator":
                    values = codecs.decode_metrics(msg, "sm_simulator")
                    if values.get("final") == 1:
                        finals.append(values)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, on_diag, topics.DIAGNOSTICS.qos)
        deadline_ok = wait_for(lambda: (rclpy.spin_once(node, timeout_sec=0.05), bool(finals))[1], 30, interval=0)
        assert deadline_ok, log.read_text()[-2000:]
        assert proc.wait(timeout=30) == 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        reap([proc])
