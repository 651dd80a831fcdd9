"""sm-mujoco-arm as a robot: joint states with velocities, a best-effort scan that is MuJoCo's reading
at the measured joints, the tip as ground truth, interpolated trajectories with real settling."""
from __future__ import annotations

import array
import contextlib
import time

import numpy as np
import pytest

pytest.importorskip("mujoco")
rclpy = pytest.importorskip("rclpy")

from builtin_interfaces.msg import Duration  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from sensor_msgs.msg import JointState, LaserScan  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from sm_msgs_py import topics  # noqa: E402
from sm_sim import make_world  # noqa: E402
from proc_util import reap, start  # noqa: E402

pytestmark = pytest.mark.integration
NAMES = ["joint1", "joint2", "joint3", "joint4"]


def spin(node, predicate, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.02)
        if predicate():
            return True
    return bool(predicate())


@contextlib.contextmanager
def mujoco_arm(tmp_path, *params: str):
    """sm-mujoco-arm in its own process and a test node subscribed to what it publishes; the node's
    log is checked for tracebacks once it is reaped."""
    log = tmp_path / "mujoco_arm.log"
    args = ["-m", "sm_sim.nodes.mujoco_arm", "--ros-args", "-p", "seed:=3", "-p", "scene:=MTM"]
    for p in params:
        args += ["-p", p]
    proc = start(args, log)
    rclpy.init()
    node = rclpy.create_node("test_mujoco_arm")
    got = {"js": [], "scan": [], "tip": [], "scene": []}
    node.create_subscription(JointState, topics.ROBOT_JOINT_STATES, got["js"].append, topics.COMMAND_QOS)
    node.create_subscription(LaserScan, topics.ROBOT_SCAN, got["scan"].append, topics.SENSOR_QOS)
    node.create_subscription(PointStamped, topics.ROBOT_TIP, got["tip"].append, topics.SENSOR_QOS)
    node.create_subscription(PointStamped, topics.ROBOT_SCENE, got["scene"].append, topics.HISTORY_QOS)
    try:
        yield node, got, log
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        reap([proc])
    text = log.read_text()
    assert "Traceback" not in text, text[-3000:]


def wait_ready(node, got, log, command_topic: str) -> None:
    assert spin(node, lambda: got["js"] and got["scan"] and got["tip"] and got["scene"]
                and node.count_subscribers(command_topic) >= 1, 90), log.read_text()


def test_mujoco_arm_node_moves_settles_and_reads(tmp_path):
    with mujoco_arm(tmp_path) as (node, got, log):
        traj = node.create_publisher(JointTrajectory, "/arm_controller/joint_trajectory", topics.COMMAND_QOS)
        wait_ready(node, got, log, "/arm_controller/joint_trajectory")
        world = make_world("mujoco_arm", 3)
        js = got["js"][-1]
        assert list(js.name) == NAMES and len(js.velocity) == 4
        q0 = np.array(js.position)                                           # held at zero, stretched out:
        assert abs(q0[0]) < 1e-6 and -0.04 < q0[1] < -0.005                  # the shoulder sags under gravity
        # a rest-to-rest quintic (the bridge's command, joints in another order): it moves, then settles
        target = np.array([0.8, 0.3, -0.6, 0.4])
        order = [2, 0, 3, 1]
        zeros = array.array("d", [0.0] * 4)
        msg = JointTrajectory(joint_names=[NAMES[i] for i in order], points=[JointTrajectoryPoint(
            positions=array.array("d", target[order]), velocities=zeros, accelerations=zeros,
            time_from_start=Duration(sec=0, nanosec=600_000_000))])
        n_scene = len(got["scene"])
        traj.publish(msg)
        assert spin(node, lambda: len(got["scene"]) > n_scene, 10)            # MTM: the room moved first
        moving = []

        def settled():
            if not got["js"]:
                return False
            m = got["js"][-1]
            q, v = np.array(m.position), np.array(m.velocity)
            moving.append(np.abs(v).max())
            return np.all(np.abs(q - target) < [0.01, 0.04, 0.03, 0.02]) and np.abs(v).max() < 0.05
        assert spin(node, settled, 20), (got["js"][-1], log.read_text()[-2000:])
        assert max(moving) > 0.5                                            # it really moved
        # hold still a moment; the latest scan and tip are MuJoCo's readings at the measured joints
        got["scan"].clear(), got["tip"].clear()
        assert spin(node, lambda: len(got["scan"]) >= 3 and len(got["tip"]) >= 3, 10)
        q = np.array(got["js"][-1].position)
        t = np.array([got["scene"][-1].point.x, got["scene"][-1].point.y])
        tip = got["tip"][-1].point
        np.testing.assert_allclose([tip.x, tip.y, tip.z], world.sensor_position(q)[0], atol=5e-3)
        s, ok = world.sense(q, t)
        r = np.array(got["scan"][-1].ranges, dtype=np.float64)
        assert ok[0] == bool(np.all(np.isfinite(r) | np.isinf(r))) and len(r) == 16
        if ok[0]:
            expect = np.where(s[0] >= world.max_range, np.inf, s[0])
            fin = np.isfinite(expect)
            assert np.median(np.abs(r[fin] - expect[fin])) < 5e-3


def test_mujoco_arm_forward_controller_steps_and_overshoots(tmp_path):
    """The forward_command_controller stand-in: a Float64MultiArray (the controller's joint order)
    steps the reference; the PD-driven joint overshoots on its way, then holds the new value."""
    with mujoco_arm(tmp_path, "controller_type:=forward") as (node, got, log):
        fwd = node.create_publisher(Float64MultiArray, "/arm_controller/commands", topics.COMMAND_QOS)
        wait_ready(node, got, log, "/arm_controller/commands")
        assert node.count_subscribers("/arm_controller/joint_trajectory") == 0   # one controller, as on a real arm
        fwd.publish(Float64MultiArray(data=array.array("d", [0.3, 0.3, -0.6, 0.4])))
        peak = []

        def stepped_and_still() -> bool:
            """Past 0.3 on the way up from 0, then still near 0.3 (an observable end: the
            simulation falls behind wall time on a busy machine, so no fixed time is enough)."""
            peak.append(got["js"][-1].position[0])
            tail = peak[-20:]
            return (max(peak) > 0.3 + 0.01 and len(tail) == 20 and max(tail) - min(tail) < 2e-3
                    and abs(tail[-1] - 0.3) < 0.01)
        assert spin(node, stepped_and_still, 20), (max(peak), peak[-20:])
