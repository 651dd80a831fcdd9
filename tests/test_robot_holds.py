"""The explorer's hold (one point at its last measured pose, marked ``sm_hold``) stops the stand-in
arms where they are. sm-mujoco-arm used to check the hold's point like a target, so a stale or
sagging pose just outside the limits made it reject the stop as a bad message and keep moving."""
from __future__ import annotations

import array
import time

import pytest

pytest.importorskip("mujoco")
rclpy = pytest.importorskip("rclpy")

from builtin_interfaces.msg import Duration  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from sm_msgs_py import topics  # noqa: E402
from sm_sim.ros import robot_io  # noqa: E402
from proc_util import reap, start  # noqa: E402

pytestmark = pytest.mark.integration
NAMES = ["joint1", "joint2", "joint3", "joint4"]


def test_mujoco_arm_stops_on_a_hold_whose_point_is_outside_the_limits(tmp_path):
    """The stand-in's stop-where-you-are mode (hold_as_controller:=false): a stale hold point, even
    one outside the limits, is not followed. By default it follows a hold's point as a controller
    does; the explorer's holds are then planned from the measured pose (test_robot_first_day)."""
    log = tmp_path / "mujoco_arm.log"
    proc = start(["-m", "sm_sim.nodes.mujoco_arm", "--ros-args", "-p", "seed:=1", "-p", "scene:=MM",
                  "-p", "hold_as_controller:=false"], log)
    rclpy.init()
    node = rclpy.create_node("test_hold")
    js: list = []
    node.create_subscription(JointState, topics.ROBOT_JOINT_STATES, js.append, topics.COMMAND_QOS)
    traj = node.create_publisher(JointTrajectory, "/arm_controller/joint_trajectory", topics.COMMAND_QOS)

    def spin(pred, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not pred():
            rclpy.spin_once(node, timeout_sec=0.02)
        return pred()
    try:
        assert spin(lambda: js and node.count_subscribers("/arm_controller/joint_trajectory") >= 1, 90), log.read_text()
        zeros = array.array("d", [0.0] * 4)
        traj.publish(JointTrajectory(joint_names=NAMES, points=[JointTrajectoryPoint(
            positions=array.array("d", [1.5, 0.0, 0.0, 0.0]), velocities=zeros, accelerations=zeros,
            time_from_start=Duration(sec=4, nanosec=0))]))
        assert spin(lambda: js[-1].position[0] > 0.2, 20), js[-1]          # on its way to 1.5
        at_hold = js[-1].position[0]
        stale = [20.0, 0.0, 0.0, 0.0]                                         # outside every joint limit
        traj.publish(robot_io.encode_hold(stale, NAMES, 0.5))
        assert spin(lambda: "hold: stopped" in log.read_text(), 20), log.read_text()[-2000:]
        js.clear()

        def settled() -> bool:
            """Still over the last 20 states: a turning point of the position actuator's ring-down
            has zero velocity too, so one slow sample is not a stop (the CI failure of stop 19)."""
            tail = [m.position[0] for m in js[-20:]]
            return len(tail) == 20 and max(tail) - min(tail) < 2e-3 and abs(js[-1].velocity[0]) < 0.01
        assert spin(settled, 30), [round(m.position[0], 4) for m in js[-20:]]
        stopped = js[-1].position[0]
        assert at_hold - 0.05 < stopped < 1.2, (at_hold, stopped)            # held near where it was, not at 1.5
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        reap([proc])
    text = log.read_text()
    assert "Traceback" not in text and "outside the joint limits" not in text, text[-3000:]
