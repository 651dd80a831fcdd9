"""The stand-in arm's physics and the motion rules an explorer follows with a real controller:
limits, rests, holds, forward steps, a lost command, the controller check."""
from __future__ import annotations

import numpy as np
import pytest

from robot_cases import NAMES, config
from sm_sim import make_world
from sm_sim.robot.fake_arm import ArmMotion, SceneSchedule


def test_fake_arm_motion_and_scene():
    m = ArmMotion(np.zeros(2), move_time=0.1)
    m.command(np.array([1.0, -1.0]), now=0.0)
    pos, vel = m.state(0.05)
    np.testing.assert_allclose(pos, [0.5, -0.5]) and np.testing.assert_allclose(vel, [10, -10])
    assert not m.arrived(0.05) and m.arrived(0.1)
    np.testing.assert_allclose(m.state(0.2)[0], [1, -1])
    m.command(np.zeros(2), now=0.2, duration=0.5)     # a trajectory's own time_from_start
    np.testing.assert_allclose(m.state(0.45)[0], [0.5, -0.5])
    w = make_world("arm", 0)
    mmt = SceneSchedule(w, "MMT", 0, block_size=2)
    moved = [mmt.before_command(i) for i in range(10)]
    assert moved == [True, False, False, False, True, False, False, False, True, False]
    assert all(SceneSchedule(w, "MTM", 0).before_command(i) for i in range(3))
    mm = SceneSchedule(w, "MM", 0)
    assert not any(mm.before_command(i) for i in range(5)) and not mm.translation.any()


def test_safe_motion_never_exceeds_the_joint_limits():
    """A UR5e-like base joint over +-2 pi at 1 s per move was 12.6 rad/s against 3.14: now every
    move's quintic peak velocity and acceleration stay within the limits, max_step bounds the step."""
    from sm_sim.robot.motion import SafeMotion
    low, high = [-6.28, -3.0], [6.28, 3.0]
    m = SafeMotion(low, high, max_velocity=[3.14, 1.0], max_acceleration=[2.0, 2.0], time_from_start=1.0,
                   rng=np.random.default_rng(0))
    assert m.check_start([0.0, 3.5], 0.01, ["base", "shoulder"]).startswith("start pose shoulder=3.5000 is outside")
    assert m.check_start([0.0, 0.0], 0.01, ["base", "shoulder"]) == ""
    prev = np.zeros(2)
    for _ in range(200):
        mv = m.plan()
        d = np.abs(mv.target - prev)
        assert mv.duration >= 1.0
        assert np.all(1.875 * d / mv.duration <= np.array([3.14, 1.0]) + 1e-9)          # peak velocity
        assert np.all(5.7735 * d / mv.duration ** 2 <= 2.0 + 1e-9)                       # peak acceleration
        assert np.all(mv.target >= low) and np.all(mv.target <= high)
        prev = mv.target
    m = SafeMotion(low, high, max_velocity=1.0, max_step=0.2, time_from_start=0.5, rng=np.random.default_rng(1))
    m.check_start([6.2, 0.0], 0.01, ["base", "shoulder"])
    prev = np.array([6.2, 0.0])
    for _ in range(100):
        mv = m.plan()
        assert np.all(np.abs(mv.target - prev) <= 0.2 + 1e-12) and mv.target[0] <= 6.28
        prev = mv.target
    # without a known start the first move is timed over the whole box
    first = SafeMotion(low, high, max_velocity=1.0, time_from_start=0.1).plan(np.zeros(2))
    assert first.duration == pytest.approx(1.875 * 12.56)
    cfg = config(joints={"names": NAMES, "low": [-1.0, -1.0], "high": [1.0, 1.0], "max_velocity": [2.0, 4.0],
                         "max_acceleration": 8.0}, settle={"timeout": 4.0})
    assert cfg.move_duration([0.0, 0.0], [1.0, -1.0]) == pytest.approx(max(1.875 / 2.0, (5.7735 / 8.0) ** 0.5), 1e-4)


def test_trajectory_commands_stop_at_rest_and_the_hold_is_no_sample():
    from sm_sim.ros import robot_io
    msg = robot_io.encode_command([0.1, 0.2], NAMES, "trajectory", 2.5)
    (pt,) = msg.points
    assert list(pt.velocities) == [0.0, 0.0] and list(pt.accelerations) == [0.0, 0.0]
    assert pt.time_from_start.sec == 2 and pt.time_from_start.nanosec == 500_000_000
    hold = robot_io.encode_hold([0.3, 0.4], NAMES, 1.5)
    assert robot_io.is_hold(hold) and list(hold.joint_names) == NAMES and hold.header.frame_id == "sm_hold"
    (pt,) = hold.points
    assert list(pt.positions) == [0.3, 0.4] and list(pt.velocities) == [0.0, 0.0] and pt.time_from_start.sec == 1
    assert not robot_io.is_hold(msg)
    assert robot_io.is_hold(robot_io.JointTrajectory())   # an empty trajectory takes no sample either


def test_forward_commands_take_a_max_step():
    """Forward commands stream setpoints within the limits (test_robot_first_day_core): max_step
    is optional for them too, and kept when given."""
    assert config(command={"type": "forward", "max_step": 0.05}).max_step.tolist() == [0.05, 0.05]


def test_fake_arm_follows_a_rest_to_rest_quintic_and_holds():
    m = ArmMotion(np.zeros(1), move_time=0.1)
    m.command(np.array([1.0]), now=0.0, duration=1.0, smooth=True)
    for t, x in ((0.0, 0.0), (0.5, 0.5), (1.0, 1.0)):
        np.testing.assert_allclose(m.state(t)[0], [x], atol=1e-12)
    assert abs(m.state(1e-3)[1][0]) < 1e-4 and abs(m.state(1 - 1e-3)[1][0]) < 1e-4   # no velocity jump
    np.testing.assert_allclose(m.state(0.5)[1], [1.875])                             # the quintic's peak
    m.stop_now(0.5)
    np.testing.assert_allclose(m.state(2.0)[0], [0.5]) and np.testing.assert_allclose(m.state(2.0)[1], [0.0])


def test_the_stand_in_joins_a_new_point_from_its_velocity_as_a_controller_does():
    """A hold to the pose measured 0.1 s earlier, reached in 2 s (the explorer's old stop): the arm,
    moving at 0.3 rad/s, runs on past it and comes back (a joint_trajectory_controller splines from
    its current velocity). The new stop (stop_move: from the measured velocity, within the limits)
    never reverses."""
    from sm_sim.robot.stop import stop_move
    old, new = ArmMotion(np.zeros(1), 0.1), ArmMotion(np.zeros(1), 0.1)
    for m in (old, new):
        m.command(np.array([1.0]), now=0.0, duration=1.0 / 0.3 * 1.875, smooth=True)   # peak 0.3 rad/s
    t = old._seg.duration / 2
    pos, vel = old.state(t)
    measured = old.state(t - 0.1)[0]
    old.command(measured, now=t, duration=2.0, smooth=True)
    point, duration = stop_move(measured, old.state(t - 0.1)[1], [0.6], [0.5], lag=0.1)
    new.command(point, now=t, duration=duration, smooth=True)
    ts = np.linspace(t, t + 2.0, 401)
    v_old = np.array([old.state(x)[1][0] for x in ts])
    v_new = np.array([new.state(x)[1][0] for x in ts])
    assert v_old.min() < -0.05 and np.array([old.state(x)[0][0] for x in ts]).max() > pos[0] + 0.05   # runs on, reverses
    assert v_new.min() > -1e-9 and abs(new.state(t + duration)[1][0]) < 1e-9      # decelerates to rest, never back


def test_a_lost_command_is_presumed_lost_after_a_finite_timeout_from_the_config():
    """The explorer waited for a settle report forever (ack_timeout infinite): one command lost on
    the way to the bridge deadlocked the run. Now the bridge's world description gives the wait."""
    from sm_sim.babbling import FlowControl
    from sm_sim.ros import robot_io
    cfg = config(settle={"timeout": 1.5, "sensation_timeout": 0.5})
    command = robot_io.robot_world_description(cfg).parameters["command"]
    assert command["ack_timeout"] == pytest.approx(1.5 + 0.5 + 2.0)
    assert command["max_velocity"] == [10.0, 10.0] and command["start_tolerance"] == [0.01, 0.01]
    flow = FlowControl(1, command["ack_timeout"])
    flow.report({"messages": 0, "commands": 0, "attempted": 0, "valid": 0}, 0.0)
    flow.sent(1, 0.0)
    assert not flow.can_send() and flow.check_timeout(3.9) == ""
    assert "presumed lost" in flow.check_timeout(4.1) and flow.can_send() and flow.lost_commands == 1


def test_controller_check_refuses_a_velocity_controller_a_permuted_or_partial_joint_set():
    from sm_sim.robot.controller import check_controller
    j = ["a", "b", "c"]
    assert check_controller("/arm_controller", j, ["position"], None, j, "trajectory") == ""
    assert check_controller("/arm_controller", ["c", "a", "b"], ["position", "velocity"], None, j, "trajectory") == ""
    # a trajectory controller follows position trajectories whatever it commands (issue 23)
    assert check_controller("/c", j, ["velocity"], None, j, "trajectory") == ""
    assert "rejects every goal" in check_controller("/c", j + ["d"], ["position"], None, j, "trajectory")
    assert check_controller("/fwd", j, None, "position", j, "forward") == ""
    assert "keep the arm moving" in check_controller("/fwd", j, None, "velocity", j, "forward")
    assert "in the controller's order" in check_controller("/fwd", ["b", "a", "c"], None, "position", j, "forward")
    assert "no 'joints' parameter" in check_controller("/x", None, None, None, j, "forward")
