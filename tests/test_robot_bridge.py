"""The sm-robot bridge process under bad input: it counts, warns, recovers and loses nothing good.

The test plays the arm (commands, joint states, scans with its own stamps) over DDS into a real
bridge process, pair by pair, and reads the bridge's status and transitions; an evaluator process
without ground truth must publish the loss and say that Q is unavailable.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState, LaserScan
from std_msgs.msg import Float32MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from sm_msgs_py import cdr, codecs, topics
from sm_sim.ros import robot_io
from proc_util import reap, start, wait_for

pytestmark = pytest.mark.integration

NAMES = ["shoulder", "elbow"]
CONFIG = """
name: test_arm
joints: {names: [shoulder, elbow], low: [-1.0, -1.0], high: [1.0, 1.0], max_velocity: 10.0}
command: {topic: /arm/joint_trajectory, type: trajectory, time_from_start: 0.1}
joint_states: {topic: /arm/joint_states, stamp_bound: 0.001}
sensation: {topic: /arm/scan, type: LaserScan, size: 3}
settle: {position_tolerance: 0.01, velocity_threshold: 0.05, settle_time: 0.0, timeout: 1.0,
         sensation_timeout: 0.8, silent_warning: 0.5}
probe: {per_joint: 2}
transitions_per_message: 1
"""


class Arm:
    """The test's arm: its own clock (stamps), publishers with a real driver's QoS."""

    def __init__(self, node) -> None:
        self.node = node
        self.t = 1_000_000_000
        self.cmd = node.create_publisher(JointTrajectory, "/arm/joint_trajectory", topics.COMMAND_QOS)
        self.js = node.create_publisher(JointState, "/arm/joint_states", topics.COMMAND_QOS)
        self.scan = node.create_publisher(LaserScan, "/arm/scan", topics.SENSOR_QOS)  # best effort
        self.status: dict = {}
        self.rows: list = []
        self.metrics: list = []
        self.world = None
        self.probe = None
        self.status_stamps: list = []
        node.create_subscription(DiagnosticArray, topics.SIMULATOR_STATUS.name, self.on_status, topics.SIMULATOR_STATUS.qos)
        node.create_subscription(Float32MultiArray, topics.TRANSITIONS.name,
                                 lambda m: self.rows.append(codecs.decode_transitions(m, 2, 3)), topics.STREAM_QOS)
        node.create_subscription(DiagnosticArray, topics.METRICS.name,
                                 lambda m: self.metrics.append(codecs.decode_metrics(m)), topics.METRICS.qos)
        node.create_subscription(String, topics.WORLD_DESCRIPTION.name,
                                 lambda m: setattr(self, "world", codecs.decode_world_description(m)), topics.LATCHED_QOS)
        node.create_subscription(Float32MultiArray, topics.PROBE_MOTOR.name,
                                 lambda m: setattr(self, "probe", codecs.decode_matrix(m, "probe", "motor")),
                                 topics.LATCHED_QOS)

    def on_status(self, msg) -> None:
        self.status.update(codecs.decode_metrics(msg))
        self.status_stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)

    def spin(self, predicate, timeout: float = 20.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=0.02)
            if predicate():
                return True
        return bool(predicate())

    def tick(self, ms: int = 5) -> int:
        self.t += ms * 1_000_000
        return self.t

    def joint_state(self, positions, names=NAMES, stamp=None):
        self.js.publish(robot_io.encode_joint_state(names, positions, [0.0] * len(positions),
                                                    self.tick() if stamp is None else stamp))

    def reading(self, values, stamp=None):
        self.scan.publish(robot_io.encode_scan(values, self.tick() if stamp is None else stamp, range_max=9.0))

    def sample(self, target, scan=None, before=(), silent=False, js_names=NAMES):
        """One command: the arm settles at ``target`` (after the ``before`` joint states), then reads."""
        done = int(self.status.get("samples_done", 0))
        self.cmd.publish(robot_io.encode_command(target, NAMES, "trajectory", 0.1))
        time.sleep(0.05)  # let the command arrive first, as on a real graph
        for b in before:
            b()
        for _ in range(3):
            self.joint_state(target, names=js_names) if js_names == NAMES else \
                self.joint_state(list(target[:1]) + [0.5], names=js_names)
        if not silent:
            self.reading(scan if scan is not None else self.expected(target))
        assert self.spin(lambda: self.status.get("samples_done", 0) > done), self.status

    @staticmethod
    def expected(target):
        return np.array([target[0], target[1], 2.0 + target[0] * target[1]], np.float32)


@pytest.fixture
def bridge(tmp_path):
    config = tmp_path / "robot.yaml"
    config.write_text(CONFIG)
    procs = [start(["-m", "sm_sim.nodes.robot", "--ros-args", "-p", f"config:={config}"], tmp_path / "robot.log"),
             start(["-m", "sm_learner.nodes.evaluator", "--ros-args", "-p", "ground_truth:=false"],
                   tmp_path / "evaluator.log")]
    rclpy.init()
    node = rclpy.create_node("test_arm")
    arm = Arm(node)
    try:
        assert arm.spin(lambda: node.count_subscribers("/arm/joint_states") >= 1
                        and node.count_subscribers("/arm/scan") >= 1 and node.count_subscribers("/arm/joint_trajectory") >= 1
                        and node.count_publishers(topics.TRANSITIONS.name) >= 1 and arm.status
                        and node.count_subscribers(topics.LEARNER_STATUS.name) >= 1, 90), (tmp_path / "robot.log").read_text()
        yield arm, procs, tmp_path
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        reap(procs)


def test_bad_input_is_counted_and_good_pairs_survive(bridge):
    arm, procs, tmp = bridge
    good = []
    # pair 0: good
    arm.sample([0.1, 0.2]); arm.sample([0.3, 0.4]); good.append(([0.1, 0.2], [0.3, 0.4]))
    # pair 1: joint states without a configured joint: the first half times out as joint_missing
    arm.sample([0.5, 0.5], js_names=["shoulder", "gripper"]); arm.sample([0.2, 0.1])
    # pair 2: NaN positions are rejected, the good states after them still settle; then a scan of
    # the wrong size is the first reading after settling: that half fails (the next is not taken)
    arm.sample([-0.5, 0.5], before=[lambda: arm.joint_state([math.nan, 0.5])])
    arm.sample([0.6, -0.6], scan=np.ones(5, np.float32))
    # pair 3: a joint state stamped back in time is rejected and changes nothing; so is a payload
    # cut short (the bridge reads the bytes itself: counted, named, not lost inside Fast DDS)
    cut = cdr.serialize(robot_io.encode_joint_state(NAMES, [0.9, 0.9], [0.0, 0.0], arm.t))[:30]
    arm.sample([-0.1, -0.2], before=[lambda: arm.joint_state([0.9, 0.9], stamp=arm.t - 10**9),
                                     lambda: arm.js.publish(cut)])
    arm.sample([-0.3, 0.7]); good.append(([-0.1, -0.2], [-0.3, 0.7]))
    # pair 4: the sensor goes silent (warning, sensation_missing), then comes back
    arm.sample([0.0, 0.9], silent=True)
    time.sleep(0.3)
    arm.sample([0.9, 0.0])
    # pair 5: good again, with an inf (no return) reading mapped to the scan's range_max
    arm.sample([0.4, -0.4], scan=np.array([0.4, np.inf, 1.84], np.float32)); arm.sample([-0.7, -0.7])
    assert arm.spin(lambda: len(arm.rows) >= 3 and arm.status.get("published", 0) >= 3)
    s = arm.status
    assert (s["attempted"], s["valid"], s["discarded"]) == (6, 3, 3), s
    assert s["discarded.joint_missing"] == s["discarded.invalid_reading"] == s["discarded.sensation_missing"] == 1
    assert s["rejected.joint_missing"] == 3 and s["rejected.invalid_joint_state"] == 1
    assert s["rejected.stamp_backwards"] == 1 and s["rejected.invalid_reading"] == 1
    rows = [(r.m_t[0], r.s_t[0], r.m_t1[0], r.s_t1[0]) for r in arm.rows]
    for (m_t, m_t1), (rm_t, rs_t, rm_t1, rs_t1) in zip(good, rows):
        np.testing.assert_array_equal(rm_t, np.float32(m_t)) and np.testing.assert_array_equal(rm_t1, np.float32(m_t1))
        np.testing.assert_array_equal(rs_t, arm.expected(m_t))
        np.testing.assert_array_equal(rs_t1, arm.expected(m_t1))
    np.testing.assert_array_equal(rows[2][1], np.array([0.4, 9.0, 1.84], np.float32))
    assert all(p.poll() is None for p in procs)
    assert wait_for(lambda: "is back" in (tmp / "robot.log").read_text(), 20)
    log = (tmp / "robot.log").read_text()
    assert "no sensation on /arm/scan for" in log and "sensation on /arm/scan is back" in log
    assert "joint_missing" in log and "sensation of 5 values: the config says sensation.size=3" in log
    assert "rejected a message on /arm/joint_states" in log and "bytes': not a sensor_msgs/msg/JointState" in log
    assert s["rejected"] >= 1, s
    # the pose's age as each status leaves, the status stamped (the explorer's hold ages the pose by both)
    assert 0.0 <= s["pose_age"] < 60.0 and s["pose.0"] == pytest.approx(-0.7), s
    assert arm.status_stamps and min(arm.status_stamps) > 0 and arm.status_stamps == sorted(arm.status_stamps)
    # the world description and the regular probe grid inside the limits (no ground truth)
    assert arm.world.joint_names == tuple(NAMES) and arm.world.parameters["ground_truth"] is False
    np.testing.assert_allclose(arm.probe, [[-0.5, -0.5], [-0.5, 0.5], [0.5, -0.5], [0.5, 0.5]])


def test_evaluator_without_ground_truth_says_q_is_unavailable(bridge):
    arm, _, tmp = bridge
    pub = arm.node.create_publisher(DiagnosticArray, topics.LEARNER_STATUS.name, topics.LEARNER_STATUS.qos)
    assert arm.spin(lambda: pub.get_subscription_count() >= 1
                    and arm.node.count_publishers(topics.METRICS.name) >= 1, 30)
    for step in range(250, 250 * 20, 250):  # until the metrics subscription has matched too
        pub.publish(codecs.encode_metrics({"step": step, "loss": 0.5}, "sm_learner"))
        if arm.spin(lambda: arm.metrics, 1.0):
            break
    assert arm.metrics, (tmp / "evaluator.log").read_text()
    m = arm.metrics[-1]
    assert m["step"] % 250 == 0 and m["loss"] == 0.5 and m["Q_available"] == 0 and math.isnan(m["Q_p"])
    assert wait_for(lambda: "Q_p and Q_h unavailable" in (tmp / "evaluator.log").read_text(), 20)


@pytest.mark.parametrize("module, flag, expect", [
    ("sm_sim.nodes.robot", "--help", ["sm-robot: the robot bridge", "fail_after (integer, default 50, range [0, inf])",
                                      "config (string, default '')"]),
    ("sm_sim.nodes.fake_arm", "-h", ["sm-fake-arm: a stand-in robot arm", "clock_offset (double, default 0.0",
                                     "position_only (bool, default False)"]),
])
def test_help_prints_purpose_and_parameters_and_starts_nothing(module, flag, expect, tmp_path):
    """`sm-robot --help` failed (no config) and `sm-fake-arm --help` started the node."""
    import subprocess
    import sys
    from proc_util import REPO
    out = subprocess.run([sys.executable, "-m", module, flag], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    for text in expect:
        assert text in out.stdout, out.stdout[-3000:]
