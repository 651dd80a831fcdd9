"""A real arm's first day, the pure parts (issue 23): clock skew judged by its sign, a gripper's own
joint states, the speed slider, the arm that does not follow, forward streams, the stop."""
from __future__ import annotations

import numpy as np
import pytest

from sm_sim.robot import Pairer, RobotConfigError
from sm_sim.robot.controller import FIX_OFF, check_controller
from sm_sim.robot.motion import setpoints
from sm_sim.robot.stop import stop_move
from sm_sim.robot.failures import FIXES
from sm_sim.robot.watch import ControllerClock, MotionWatch
from robot_cases import MS, NAMES, config
from test_robot_pairing import TARGETS, RealArm, _assert_no_mispairing


def test_a_sensor_that_arrives_late_pairs_correctly_and_only_one_stamped_ahead_is_clock_skew():
    """Scans stamped 0.3 s behind their arrival (transport latency, or a clock behind): before, every
    sample failed as clock_skew (|skew| > clock.max_skew) and the fix said stamp_source: arrival,
    which makes stamps worse. They pair correctly, later; only a sensor ahead mis-pairs."""
    p = Pairer(config(settle={"settle_time": 0.01}))
    arm = RealArm(p, scan_skew_ns=-300 * MS)
    for tg in TARGETS:
        arm.command(tg, ms=500)
    assert p.failures["clock_skew"] == 0 and p.failures["latency"] == 0, p.failures
    assert len(_assert_no_mispairing(p, TARGETS)) == 3
    p = Pairer(config(settle={"settle_time": 0.01}))
    ahead = RealArm(p, scan_skew_ns=300 * MS)
    for tg in TARGETS:
        ahead.command(tg, ms=500)
    assert p.failures["clock_skew"] == 6 and "ahead of the joint states'" in p.last_failure.detail


def test_latency_beyond_its_bound_fails_as_latency_naming_the_right_fix():
    p = Pairer(config(settle={"settle_time": 0.01}, sensation={"max_latency": 0.1}))
    arm = RealArm(p, scan_skew_ns=-300 * MS)
    for tg in TARGETS:
        arm.command(tg, ms=500)
    assert p.failures["latency"] == 6 and p.failures["clock_skew"] == 0, p.failures
    assert "sensation.max_latency=0.1 s" in p.last_failure.detail
    assert "raise sensation.max_latency" in p.diagnosis() and "would make it worse" in FIXES["latency"]
    assert "ahead" in FIXES["clock_skew"]


def test_a_grippers_own_joint_states_are_ignored_and_counted_apart():
    """A JointState naming none of the configured joints (a gripper's driver on /joint_states) was
    counted joint_missing and relabelled later timeouts; now it is not ours, and not a fault."""
    p = Pairer(config())
    arm = RealArm(p)
    for k, tg in enumerate(TARGETS):
        p.joint_state(["finger_joint"], [0.01], [0.0], arm.t + 1, arm.t + 1)
        arm.command(tg)
    assert p.rejected["joint_missing"] == 0 and p.foreign_joint_states == len(TARGETS)
    assert p.counters()["foreign_joint_states"] == len(TARGETS) and p.samples_ok == 6


def test_the_settle_timeout_runs_on_the_controllers_time():
    """At a 20 % slider a move takes 5x as long: the timeout stretches by the same factor, and at 0 %
    (the controller holds) it never runs out; the failure message names the slider."""
    p = Pairer(config(settle={"timeout": 0.5}))
    p.speed_scaling(0.2, 0)
    p.command([0.5, 0.5], 0)
    for t in range(1, 2000):            # 2 s of wall time: 0.4 s of the controller's
        p.joint_state(["j1", "j2"], [0.0, 0.0], [0.0, 0.0], t * MS, t * MS)
    assert p.failures["timeout"] == 0
    p.speed_scaling(0.0, 2000 * MS)
    for t in range(2000, 10000, 2):     # 8 s at 0 %: paused, no failure
        p.joint_state(["j1", "j2"], [0.0, 0.0], [0.0, 0.0], t * MS, t * MS)
    assert p.failures["timeout"] == 0
    p.speed_scaling(0.2, 10000 * MS)
    for t in range(10000, 12000, 2):
        p.joint_state(["j1", "j2"], [0.0, 0.0], [0.0, 0.0], t * MS, t * MS)
    assert p.failures["timeout"] == 1
    assert "speed scaling was down to 0 %" in p.last_failure.detail, p.last_failure.detail


def test_a_controller_clock_stops_with_the_slider():
    c = ControllerClock(0.0)
    c.set_scaling(0.5, 0.0)
    assert c.advance(2.0) == pytest.approx(1.0)
    c.set_scaling(0.0, 2.0)
    assert c.advance(10.0) == pytest.approx(1.0)


def test_an_arm_that_does_not_move_after_a_command_is_named():
    w = MotionWatch([0.01, 0.01], NAMES)
    w.sent(3, [0.0, 0.0], [0.3, 0.0], duration=2.0, wall=0.0, controller_time=0.0)
    assert w.observe([0.0, 0.0], wall=1.5, controller_time=1.5) == ""       # feedback latency (a loaded chain lags)
    assert w.observe([0.002, 0.0], wall=2.1, controller_time=0.8) == ""     # half the move not due yet
    why = w.observe([0.002, 0.0], wall=2.2, controller_time=1.1)
    assert "did not move after command 3" in why and "protective" in why
    # a backlogged bridge: its pose was already 1.5 s old when reported, so not yet evidence
    w.sent(7, [0.0, 0.0], [0.3, 0.0], duration=0.1, wall=0.0, controller_time=0.0)
    assert w.observe([0.0, 0.0], wall=3.0, controller_time=3.0, lag=1.5) == ""
    assert "did not move after command 7" in w.observe([0.0, 0.0], wall=3.6, controller_time=3.6, lag=1.5)
    # a "lag" of a minute is a clock that stepped, not a backlog: the watch still judges, after 10 s
    w.sent(8, [0.0, 0.0], [0.3, 0.0], duration=0.1, wall=0.0, controller_time=0.0)
    assert w.observe([0.0, 0.0], wall=11.5, controller_time=11.5, lag=60.0) == ""
    assert "did not move after command 8" in w.observe([0.0, 0.0], wall=12.1, controller_time=12.1, lag=60.0)
    w.sent(4, [0.0, 0.0], [0.3, 0.0], duration=2.0, wall=2.0, controller_time=2.0)
    assert w.observe([0.05, 0.0], wall=3.5, controller_time=3.5) == ""      # it moves: fine
    w.sent(5, [0.0, 0.0], [0.02, 0.0], duration=1.0, wall=4.0, controller_time=4.0)
    assert w.observe([0.0, 0.0], wall=9.0, controller_time=9.0) == ""       # too small a step to judge
    w.sent(6, [0.0, 0.0], [0.3, 0.0], duration=2.0, wall=10.0, controller_time=10.0)
    assert w.observe([0.0, 0.0], wall=20.0, controller_time=10.5) == ""     # a slider at 25 %: not due


def test_a_forward_stream_keeps_every_step_within_the_limits():
    start, target, rate = np.array([0.0, 1.0]), np.array([0.4, 0.9]), 100.0
    from sm_sim.robot.config import move_duration
    d = move_duration(target - start, np.array([0.3, 0.3]), np.array([0.6, 0.6]), 0.5)
    sp = setpoints(start, target, d, rate)
    assert np.array_equal(sp[-1], target) and len(sp) == int(np.ceil(d * rate))
    steps = np.abs(np.diff(np.vstack([start, sp]), axis=0)) * rate
    assert steps.max() <= 0.3 * 1.0001, steps.max()        # no setpoint jumps faster than max_velocity


def test_the_stop_decelerates_within_the_limits_from_the_measured_velocity():
    point, duration = stop_move([0.0, 1.0, 2.0], [0.3, -0.2, 0.0], [0.6, 0.6, 0.6], [0.5] * 3, lag=0.1)
    assert duration == pytest.approx(0.75)
    np.testing.assert_allclose(point, [0.3 * (0.1 + 0.375), 1.0 - 0.2 * 0.475, 2.0])
    assert stop_move([0.0], [0.0], None, [0.5], lag=0.1)[1] == pytest.approx(0.2)   # at rest: a short hold


def test_forward_commands_stream_at_a_sane_rate():
    cfg = config(command={"type": "forward"})             # max_step no longer required: the stream keeps the limits
    assert cfg.stream_rate == 100.0 and cfg.max_step is None
    with pytest.raises(RobotConfigError, match="command.stream_rate=5.0"):
        config(command={"type": "forward", "stream_rate": 5.0})


def test_the_safety_topics_and_their_unit_are_read():
    cfg = config(safety={"program_running": "/io_and_status_controller/robot_program_running",
                         "speed_scaling": "/speed_scaling_state_broadcaster/speed_scaling", "speed_scaling_unit": "percent"})
    assert cfg.speed_scaling_unit == "percent" and cfg.program_running_topic.endswith("robot_program_running")
    with pytest.raises(RobotConfigError, match="safety.speed_scaling_unit"):
        config(safety={"speed_scaling_unit": "ratio"})
    with pytest.raises(RobotConfigError, match="safety.bogus"):
        config(safety={"bogus": 1})


def test_the_controller_rules_accept_what_real_controllers_declare():
    jtc = dict(joints=["j1", "j2"], command_interfaces=None, interface_name=None, config_joints=NAMES)
    assert check_controller("/c", command_type="trajectory", **jtc) == ""
    for interfaces in (["position"], ["velocity"], ["effort"]):     # every trajectory controller follows positions
        assert check_controller("/c", **{**jtc, "command_interfaces": interfaces}, command_type="trajectory") == ""
    assert "interpolation_method='none'" in check_controller("/c", **jtc, command_type="trajectory",
                                                             interpolation_method="none")
    assert "lifecycle state 'inactive'" in check_controller("/c", **jtc, command_type="trajectory", state="inactive")
    fwd = dict(joints=["j1", "j2"], command_interfaces=None, config_joints=NAMES, command_type="forward")
    assert check_controller("/f", interface_name="position", **fwd) == ""
    assert "velocity controller" in check_controller("/f", interface_name="velocity", **fwd)
    assert FIX_OFF == "-p explorer.controller_check=false"


def test_the_refusals_fix_text_is_what_sm_launch_parses():
    from sm_learner.experiment.launch.cli import parse_param
    node, name, value = parse_param(FIX_OFF.split(" ", 1)[1])
    assert (node, name, value) == ("explorer", "controller_check", False)


def test_a_backlogged_stream_reports_its_lag_apart_from_the_clock_offset():
    """The bridge reports how far behind its latest joint state arrived (lag.joint_states): the
    explorer's motion watch takes it off, so a starved bridge's stale pose pauses nothing."""
    from sm_sim.robot.clock_watch import LatencyWatch
    w = LatencyWatch()
    for k in range(50):                                  # a clock 0.3 s off, read promptly
        w.add(k * 10_000_000 + 300_000_000, k * 10_000_000)
    assert w.latency_ns == 300_000_000 and w.lag_ns == 0
    w.add(2_000_000_000, 500_000_000)                    # read 1.2 s later than the offset explains
    assert w.latency_ns == 300_000_000 and w.lag_ns == 1_200_000_000
    for k in range(1500):                                # a backlog longer than the 10 s window
        w.add(3_000_000_000 + k * 10_000_000 + 900_000_000, 3_000_000_000 + k * 10_000_000)
    assert w.latency_ns == 900_000_000 and w.floor == 300_000_000   # the skew check reads the floor
    assert w.lag_ns == 600_000_000          # and so does the lag: a backlog that outlasts the window is one
