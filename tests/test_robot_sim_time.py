"""The bridge under ``use_sim_time:=true`` (sm-play --clock replaying a session): its arrival
clock, and so its settle timeout, follow /clock, not wall time. With /clock held still, a command
that never settles does not time out however long the wall clock runs; when /clock moves past
``settle.timeout`` it does, at once. (Before, this was documented and never exercised.)"""
from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from sm_msgs_py import codecs, topics  # noqa: E402
from sm_sim.ros import robot_io  # noqa: E402
from proc_util import reap, start  # noqa: E402

pytestmark = pytest.mark.integration
NAMES = ["shoulder", "elbow"]
CONFIG = """
name: sim_time_arm
joints: {names: [shoulder, elbow], low: [-1.0, -1.0], high: [1.0, 1.0], max_velocity: 10.0}
command: {topic: /arm/joint_trajectory, type: trajectory, time_from_start: 0.1}
joint_states: {topic: /arm/joint_states}
sensation: {topic: /arm/scan, type: LaserScan, size: 3}
settle: {position_tolerance: 0.01, velocity_threshold: 0.05, settle_time: 0.0, timeout: 1.0, sensation_timeout: 0.8}
"""
T0 = 1_000 * 10**9          # the replayed session's clock: far from wall time


def test_the_settle_timeout_follows_the_clock_topic_under_use_sim_time(tmp_path):
    config = tmp_path / "robot.yaml"
    config.write_text(CONFIG)
    log = tmp_path / "robot.log"
    proc = start(["-m", "sm_sim.nodes.robot", "--ros-args", "-p", f"config:={config}", "-p", "use_sim_time:=true",
                  "-p", "fail_after:=0"], log)
    rclpy.init()
    node = rclpy.create_node("test_sim_time")
    status: dict = {}
    node.create_subscription(DiagnosticArray, topics.SIMULATOR_STATUS.name,
                             lambda m: status.update(codecs.decode_metrics(m)), topics.SIMULATOR_STATUS.qos)
    clock = node.create_publisher(Clock, "/clock", QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                                               reliability=ReliabilityPolicy.RELIABLE))
    cmd = node.create_publisher(JointTrajectory, "/arm/joint_trajectory", topics.COMMAND_QOS)
    js = node.create_publisher(JointState, "/arm/joint_states", topics.COMMAND_QOS)
    # the clock: before the command it runs at wall rate (the bridge's timers, its status among
    # them, run on it: a clock held from the start would leave the test nothing to wait on)
    t_start = time.monotonic()
    sim = {"ns": T0, "live": True}

    def spin_until(predicate, timeout: float) -> bool:
        """Spin, publishing /clock (held at sim['ns']) and a joint state far from the target every 20 ms."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if sim["live"]:
                sim["ns"] = T0 + int((time.monotonic() - t_start) * 1e9)
            clock.publish(Clock(clock=robot_io.stamp_from_ns(sim["ns"])))
            js.publish(robot_io.encode_joint_state(NAMES, [0.0, 0.0], [0.0, 0.0], sim["ns"]))
            rclpy.spin_once(node, timeout_sec=0.02)
            if predicate():
                return True
        return bool(predicate())
    try:
        assert spin_until(lambda: cmd.get_subscription_count() and clock.get_subscription_count() and status, 90), \
            log.read_text()
        sim["live"] = False
        base = sim["ns"]
        cmd.publish(robot_io.encode_command([0.5, 0.5], NAMES, "trajectory", 0.1))
        sent = time.monotonic()
        # /clock runs at a quarter of wall time and stops at 0.8 s (under settle.timeout = 1 s): three
        # times the timeout of wall time passes, joint states keep coming (the bridge counts them;
        # its status timer runs on /clock too), and the command is still waiting, not timed out
        slow = {"on": True}

        def slow_clock() -> bool:
            if slow["on"]:
                sim["ns"] = base + int(min(0.25 * (time.monotonic() - sent), 0.8) * 1e9)
            return (time.monotonic() - sent > 3.0 and status.get("received_commands", 0) == 1
                    and status.get("joint_states", 0) > 20)
        assert spin_until(slow_clock, 60), {k: status.get(k) for k in ("received_commands", "joint_states")}
        assert status.get("samples_done", 0) == 0 and status.get("failed.timeout", 0) == 0, status
        slow["on"] = False
        # /clock moves 2 s on (past settle.timeout = 1 s): the sample times out
        sim["ns"] = base + 2 * 10**9
        assert spin_until(lambda: status.get("samples_done", 0) == 1, 30), status
        assert status["failed.timeout"] == 1 and status["samples_ok"] == 0, status
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        reap([proc])
    assert "Traceback" not in log.read_text(), log.read_text()[-3000:]
