"""The hold on a stop (sm_sim.robot.stop), against the stand-in arm's controller physics.

A fresh-clone CI run on a loaded machine saw joint3 come back at 0.22 rad/s after Ctrl-C: the
explorer's pose was the bridge's, a backlog old, and the hold was extrapolated from it at the
measured velocity. These tests replay that situation without ROS: a rest-to-rest move followed by
``ArmMotion`` as joint_trajectory_controller follows it, the command and the hold each arriving
late by up to ``HOLD_LATENCY_S``, the pose up to a second old (its age known, as the bridge's
``lag.joint_states`` tells it)."""
import numpy as np
import pytest

from sm_sim.robot.config import move_duration
from sm_sim.robot.fake_arm import ArmMotion
from sm_sim.robot.motion import Quintic, setpoints
from sm_sim.robot.stop import HOLD_LATENCY_S, SLACK, PlannedMove, hold_for, stop_from, stop_move

VMAX, AMAX = np.array([0.3, 0.3, 0.3]), np.array([0.6, 0.6, 0.6])


def _after_hold(start, target, duration, delay_command, t_hold, delay_hold, point, seconds):
    """The arm's velocities from the hold's arrival until it rests, and its velocity just before."""
    arm = ArmMotion(np.asarray(start), 0.05)
    arm.command(np.asarray(target), delay_command, duration, smooth=True)
    before = arm.state(t_hold + delay_hold)[1]
    arm.command(point, t_hold + delay_hold, seconds, smooth=True)
    ts = np.linspace(t_hold + delay_hold, t_hold + delay_hold + seconds + 0.1, 150)
    return np.array([arm.state(t)[1] for t in ts]), before


def _scenarios(n, delay, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        start = rng.uniform(-1, 1, 3)
        target = start + rng.uniform(-0.5, 0.5, 3)
        duration = move_duration(target - start, VMAX, AMAX, 2.0)
        backlog = rng.choice([0.0, rng.uniform(0.0, 1.0)])
        yield (start, target, duration, rng.uniform(0, delay), rng.uniform(0, duration + 0.5),
               rng.uniform(0, HOLD_LATENCY_S), rng.uniform(0, 0.15) + backlog)


def _holds(delay, n=150):
    """Per scenario: the new hold's worst speed back and top speed, and the old hold's speed back."""
    out = []
    for start, target, duration, dc, t_hold, dh, age in _scenarios(n, delay):
        arm = ArmMotion(start, 0.05)
        arm.command(target, dc, duration, smooth=True)
        pose, vel = arm.state(t_hold - age)                     # what the explorer knows: the pose, `age` old
        move = PlannedMove.rest_to_rest(start, target, duration, sent_at=0.0)
        point, seconds, _ = hold_for(move, t_hold, pose, vel, age, 0.01, AMAX, VMAX)
        old_point, old_seconds = stop_move(pose, vel, AMAX, VMAX, 0.05)   # before: the age since arrival only
        row = []
        for p, s in ((point, seconds), (old_point, old_seconds)):
            v, before = _after_hold(start, target, duration, dc, t_hold, dh, p, s)
            way = np.where(np.abs(before) > 1e-6, np.sign(before), 0.0)
            row += [float((v * way).min()), float(np.abs(v).max())]
        out.append(row[:3])
    return np.array(out)


def test_a_hold_from_an_old_pose_neither_reverses_the_arm_nor_speeds_it_past_its_limit():
    """The move and the hold each arrive within HOLD_LATENCY_S (on time)."""
    back, fast, old_back = _holds(HOLD_LATENCY_S).T
    assert old_back.min() < -0.5 and (old_back < -0.01).sum() > 50      # the old stop came back, often
    assert back.min() > -SLACK * VMAX[0], back.min()                   # the new one never does
    assert fast.max() <= 1.05 * VMAX[0], fast.max()                    # nor runs away


def test_a_move_that_arrived_late_is_still_stopped_close_to_the_limits():
    """The move up to 0.6 s late (3x the bound; the hold on time): the pose widens the range of
    phases the hold must suit, so it cannot meet every one exactly, but it stays near."""
    back, fast, old_back = _holds(0.6).T
    assert old_back.min() < -0.5
    assert back.min() > -0.1 * VMAX[0] and fast.max() <= 1.5 * VMAX[0], (back.min(), fast.max())
    assert (back < -SLACK * VMAX[0]).mean() < 0.05, (back < -SLACK * VMAX[0]).mean()


def test_an_arm_stopped_short_of_its_move_is_held_where_it_is():
    """A protective stop mid-move: the arm rests where its plan runs at speed; the hold must not
    carry it on along the plan."""
    move = PlannedMove.rest_to_rest([0.0, 0.0], [0.5, -0.2], 3.0, sent_at=0.0)
    pose = move.state(1.2)[0]
    point, seconds, how = hold_for(move, 2.5, pose, [0.0, 0.0], 0.05, 0.001, [0.6, 0.6], [0.3, 0.3])
    assert how == "from the measured velocity, the arm rests where its move runs", how
    np.testing.assert_allclose(point, pose)
    point, seconds, how = hold_for(move, 1.3, pose, move.state(1.2)[1], 0.05, 0.001, [0.6, 0.6], [0.3, 0.3])
    assert how.startswith("from the move in flight") and point[0] > move.state(1.3)[0][0]


def test_the_phase_of_a_pose_on_the_plan_and_off_it():
    move = PlannedMove.rest_to_rest([0.0, 1.0], [0.5, 0.8], 2.0, sent_at=10.0)
    for t in (0.3, 1.0, 1.7):
        lo, hi = move.phases_of(move.state(t)[0], 0.001)
        assert lo < t < hi and hi - lo < 0.05
    assert move.phases_of([0.0, 1.0], 0.001)[0] == 0.0          # at the start: from the start on
    assert move.phases_of([0.5, 0.8], 0.001)[1] == float("inf")  # at the target: from near its end on, forever
    assert move.phases_of([0.25, 0.95], 0.001) is None          # the first joint halfway, the second not


def test_an_arm_off_its_plan_is_stopped_from_the_measurement_and_a_finished_move_at_its_target():
    move = PlannedMove.rest_to_rest([0.0], [0.5], 2.0, sent_at=0.0)
    point, seconds, how = hold_for(move, 1.0, [0.05], [0.0], 0.1, 0.001, [0.6], [0.3])
    assert how.startswith("from the measured velocity") and point == pytest.approx([0.05])   # stopped short
    point, seconds, how = hold_for(move, 5.0, [0.5], [0.0], 0.1, 0.001, [0.6], [0.3])
    assert "ended" in how and point == pytest.approx([0.5])
    point, seconds, how = hold_for(None, 5.0, [0.2], [0.1], 0.0, 0.001, [0.6], [0.3])
    assert how == "from the measured velocity, no move sent" and point[0] > 0.2 + 0.1 * HOLD_LATENCY_S


def test_a_stop_joins_the_arms_acceleration_without_coming_back():
    """Accelerating hard (a = a_max) the old p + v T / 2 is too short a stop for its T."""
    for a in (-0.6, 0.0, 0.6):
        point, seconds = stop_from(([0.0], [0.1], [a]), [0.6], [0.3])
        q = Quintic([0.0], [0.1], [a], point, seconds)
        v = np.array([q.at(t)[1][0] for t in np.linspace(0, seconds, 200)])
        assert v.min() > -SLACK * 0.3 and np.abs(v).max() <= 0.3, (a, v.min(), v.max())


def test_a_forward_hold_streams_on_from_the_streams_velocity():
    p, v, a = np.array([0.1]), np.array([0.2]), np.array([0.0])
    point, seconds = stop_from((p, v, a), [0.6], [0.3])
    rows = setpoints(p, point, seconds, 100.0, v, a)
    steps = np.diff(np.vstack([p, rows]), axis=0)[:, 0] * 100.0
    assert steps[0] == pytest.approx(0.2, abs=0.01) and steps.min() > -1e-9 and rows[-1] == pytest.approx(point)
