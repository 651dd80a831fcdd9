"""The pure pairing core on synthetic streams: settling, stamps, pairing 2k/2k+1, counts by reason."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sm_sim.robot import (Pairer, RobotConfigError, SAMPLE_FAILURES, clean_ranges, image_sensation,
                          robot_config_from_dict)
from sm_sim.robot.fake_arm import ArmMotion, SceneSchedule
from sm_sim import make_world

MS = 1_000_000
NAMES = ["j1", "j2"]


def config(**over):
    d = {"joints": {"names": NAMES, "low": [-1.0, -1.0], "high": [1.0, 1.0], "max_velocity": 10.0},
         "command": {"topic": "/arm/joint_trajectory", "type": "trajectory", "time_from_start": 0.02},
         "sensation": {"topic": "/scan", "type": "LaserScan", "size": 3},
         "settle": {"position_tolerance": 0.01, "velocity_threshold": 0.05, "settle_time": 0.010,
                    "timeout": 1.0, "sensation_timeout": 0.5}}
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(d.get(k), dict):
            d[k] = {**d[k], **v}
        else:
            d[k] = v
    return robot_config_from_dict(d)


class Stream:
    """A synthetic arm: joint states every 2 ms (extra joint, reversed order), scans every 5 ms, one clock."""

    def __init__(self, pairer: Pairer, move_ms: int = 20) -> None:
        self.p, self.t, self.move_ms = pairer, 0, move_ms
        self.pos = np.zeros(2)
        self.readings: list[tuple[int, np.ndarray, np.ndarray]] = []  # (stamp, pos, scan)

    def scan_at(self, pos):
        return np.array([pos[0], pos[1], pos[0] * pos[1] + 2.0], np.float32)

    def run(self, target, ms: int, scans: bool = True, js: bool = True):
        start = self.pos.copy()
        t_cmd = self.t
        for _ in range(ms):
            self.t += MS
            a = min(1.0, (self.t - t_cmd) / (self.move_ms * MS))
            self.pos = start + a * (np.asarray(target) - start)
            vel = np.zeros(2) if a >= 1 else (np.asarray(target) - start) / (self.move_ms * 1e-3)
            if js and (self.t // MS) % 2 == 0:
                self.p.joint_state(["gripper", "j2", "j1"], [0.5, self.pos[1], self.pos[0]],
                                   [0.0, vel[1], vel[0]], self.t, self.t)
            if scans and (self.t // MS) % 5 == 0:
                s = self.scan_at(self.pos)
                self.readings.append((self.t, self.pos.copy(), s))
                self.p.sensation(s, self.t, self.t)

    def command(self, target, ms: int = 60, **kw):
        self.p.command(target, self.t)
        self.run(target, ms, **kw)


def test_pairs_commands_2k_2k1_with_sensations_after_settling():
    p = Pairer(config())
    s = Stream(p)
    targets = [[0.5, -0.5], [0.1, 0.2], [-0.7, 0.3], [0.9, 0.9]]
    for tg in targets:
        s.command(tg)
    tr = p.pop_transitions()
    assert len(tr) == 2 and p.attempted == 2 and p.discarded == 0
    for k, t in enumerate(tr):
        np.testing.assert_array_equal(t.m_t, np.float32(targets[2 * k]))
        np.testing.assert_array_equal(t.m_t1, np.float32(targets[2 * k + 1]))
        # the sensation is the reading at the settled (target) state, not one taken on the way
        np.testing.assert_array_equal(t.s_t, s.scan_at(np.array(targets[2 * k])))
        np.testing.assert_array_equal(t.s_t1, s.scan_at(np.array(targets[2 * k + 1])))
    assert p.samples_done == p.commands == 4


def test_sensation_stamped_before_settling_is_never_taken_even_if_it_arrives_later():
    p = Pairer(config())
    p.command([0.5, 0.5], 0)
    # a scan stamped while moving (at 0.25) arrives after the joint states that show settling
    for k, ms in enumerate(range(2, 40, 2)):
        pos = min(1.0, ms / 20) * 0.5
        p.joint_state(NAMES, [pos, pos], [], ms * MS, ms * MS)
    assert p.busy and p.samples_ok == 0
    p.sensation(np.array([0.25, 0.25, 9], np.float32), 10 * MS, 41 * MS)   # old stamp, late arrival
    assert p.samples_ok == 0
    p.sensation(np.array([0.5, 0.5, 9], np.float32), 45 * MS, 46 * MS)
    assert p.samples_ok == 1 and p.finished[-1].sensation[0] == np.float32(0.5)


def test_settle_needs_the_hold_time_and_low_velocity():
    p = Pairer(config(settle={"settle_time": 0.010}))
    p.command([0.0, 0.0], 0)
    # within tolerance but moving fast (reported velocity): not settled
    for ms in range(1, 30):
        p.joint_state(NAMES, [0.005, 0.0], [1.0, 0.0], ms * MS, ms * MS)
    assert p.finished == [] and p.busy
    # still: the hold starts at 30 ms, settles at 40 ms, no earlier
    for ms in range(30, 40):
        p.joint_state(NAMES, [0.005, 0.0], [0.0, 0.0], ms * MS, ms * MS)
        p.sensation(np.ones(3, np.float32), ms * MS, ms * MS)
    assert p.samples_ok == 0
    p.joint_state(NAMES, [0.005, 0.0], [0.0, 0.0], 40 * MS, 40 * MS)
    p.sensation(np.ones(3, np.float32), 40 * MS, 40 * MS)
    assert p.samples_ok == 1 and p.finished[-1].settled_stamp_ns == 40 * MS


def test_velocity_from_positions_when_the_message_has_none():
    p = Pairer(config(settle={"settle_time": 0.0}))
    p.command([0.0, 0.0], 0)
    p.joint_state(NAMES, [0.0, 0.0], [], 1 * MS, 1 * MS)       # no velocity known yet: not settled
    p.sensation(np.ones(3, np.float32), 1 * MS, 1 * MS)
    assert p.samples_ok == 0
    p.joint_state(NAMES, [0.0, 0.0], [], 2 * MS, 2 * MS)       # zero finite difference: settled
    p.sensation(np.ones(3, np.float32), 2 * MS, 2 * MS)
    assert p.samples_ok == 1


def test_timeout_discards_and_the_pair_is_counted_by_reason():
    p = Pairer(config())
    s = Stream(p)
    s.command([0.5, 0.5])
    p.command([0.9, 0.9], s.t)          # the arm never gets there (joint states stop)
    s.run([0.9, 0.9], 1100, js=False)
    assert p.failures["timeout"] == 1 and p.discarded == 1 and p.discards["timeout"] == 1
    assert p.pop_transitions() == []
    # the next pair is good again: commands 2 and 3
    s.command([0.1, 0.1])
    s.command([0.2, 0.2])
    tr = p.pop_transitions()
    assert len(tr) == 1 and tr[0].index == 1 and p.valid == 1 and p.attempted == 2


def test_joint_missing_names_the_timeout_and_nan_is_rejected():
    p = Pairer(config())
    p.command([0.0, 0.0], 0)
    for ms in range(1, 1200, 2):
        p.joint_state(["j1", "gripper"], [0.0, 0.0], [], ms * MS, ms * MS)
    assert p.rejected["joint_missing"] > 100 and p.failures["joint_missing"] == 1
    p.command([0.0, 0.0], 1200 * MS)
    assert p.joint_state(NAMES, [np.nan, 0.0], [], 1201 * MS, 1201 * MS) == "invalid_joint_state"
    assert p.joint_state(NAMES, [0.0], [], 1202 * MS, 1202 * MS) == "invalid_joint_state"  # 2 names, 1 value
    p.tick(2300 * MS)
    assert p.failures["invalid_joint_state"] == 1 and p.discarded == 1 and p.discards["joint_missing"] == 1


def test_stamps_backwards_are_rejected_and_change_nothing():
    p = Pairer(config(settle={"settle_time": 0.0}))
    p.command([0.0, 0.0], 0)
    p.joint_state(NAMES, [0.3, 0.3], [0, 0], 10 * MS, 10 * MS)
    assert p.joint_state(NAMES, [0.0, 0.0], [0, 0], 5 * MS, 11 * MS) == "stamp_backwards"
    assert p.busy and p.samples_ok == 0
    p.sensation(np.ones(3, np.float32), 20 * MS, 20 * MS)
    assert p.sensation(np.zeros(3, np.float32), 15 * MS, 21 * MS) == "stamp_backwards"
    p.joint_state(NAMES, [0.0, 0.0], [0, 0], 22 * MS, 22 * MS)
    p.sensation(np.full(3, 2, np.float32), 23 * MS, 23 * MS)
    assert p.samples_ok == 1 and p.finished[-1].sensation[0] == 2
    assert p.rejected["stamp_backwards"] == 2


def test_invalid_first_reading_fails_the_sample_instead_of_taking_the_next():
    p = Pairer(config(settle={"settle_time": 0.0}))
    p.command([0.0, 0.0], 0)
    p.joint_state(NAMES, [0.0, 0.0], [0, 0], 1 * MS, 1 * MS)
    assert p.sensation(np.array([1, np.nan, 1], np.float32), 2 * MS, 2 * MS) == "invalid_reading"
    p.sensation(np.ones(3, np.float32), 3 * MS, 3 * MS)
    assert p.failures["invalid_reading"] == 1 and p.samples_ok == 0
    p.command([0.0, 0.0], 4 * MS)
    p.joint_state(NAMES, [0.0, 0.0], [0, 0], 5 * MS, 5 * MS)
    assert p.sensation(np.ones(4, np.float32), 6 * MS, 6 * MS) == "invalid_reading"   # wrong size
    assert p.sensation(None, 7 * MS, 7 * MS) == "invalid_reading"                    # undecodable
    assert p.discarded == 1 and p.discards["invalid_reading"] == 1


def test_silent_sensor_counts_missing_then_recovers():
    p = Pairer(config(settle={"settle_time": 0.0}))
    s = Stream(p)
    s.command([0.1, 0.1], scans=False, ms=700)
    assert p.failures["sensation_missing"] == 1
    s.command([0.2, 0.2])          # the sensor is back
    s.command([0.3, 0.3])
    s.command([0.4, 0.4])
    assert p.samples_ok == 3 and p.valid == 1 and p.discards["sensation_missing"] == 1
    assert len(p.pop_transitions()) == 1


def test_a_new_command_preempts_an_unsettled_one():
    p = Pairer(config())
    p.command([0.5, 0.5], 0)
    p.command([0.1, 0.1], 1 * MS)
    assert p.failures["preempted"] == 1 and p.commands == 2 and p.busy
    p.tick(2000 * MS)
    assert p.discarded == 1 and p.discards["preempted"] == 1


def test_ground_truth_is_paired_like_a_sensation():
    p = Pairer(config(ground_truth={"topic": "/tip", "dims": 2}, settle={"settle_time": 0.0}))
    p.command([0.0, 0.0], 0)
    p.joint_state(NAMES, [0.0, 0.0], [0, 0], 2 * MS, 2 * MS)
    p.ground_truth([9.0, 9.0, 0.0], 1 * MS, 3 * MS)   # before settling: not this sample's
    p.sensation(np.ones(3, np.float32), 3 * MS, 3 * MS)
    assert p.samples_ok == 0
    p.ground_truth([1.0, 2.0, 0.0], 4 * MS, 4 * MS)
    assert p.samples_ok == 1
    np.testing.assert_array_equal(p.finished[-1].ground_truth, [1.0, 2.0])
    p.command([0.0, 0.0], 10 * MS)
    p.joint_state(NAMES, [0.0, 0.0], [0, 0], 11 * MS, 11 * MS)
    p.sensation(np.ones(3, np.float32), 12 * MS, 12 * MS)
    p.tick(600 * MS)
    assert p.failures["ground_truth_missing"] == 1


def test_measured_motor_state_is_the_mean_of_the_hold():
    p = Pairer(config(motor_state="measured", settle={"settle_time": 0.002}))
    p.command([0.0, 0.0], 0)
    for ms, x in ((1, 0.004), (2, 0.006), (3, 0.008)):
        p.joint_state(NAMES, [x, 0.0], [0, 0], ms * MS, ms * MS)
    p.sensation(np.ones(3, np.float32), 3 * MS, 3 * MS)
    np.testing.assert_allclose(p.finished[-1].motor, [0.006, 0.0])


@settings(max_examples=40, deadline=None)
@given(st.lists(st.sampled_from(["ok", "timeout", "silent", "nan"]), min_size=1, max_size=16),
       st.integers(0, 2**31 - 1))
def test_counts_add_up_and_nothing_is_mispaired(outcomes, seed):
    """Whatever fails, attempted = valid + discarded, reasons sum up, and every transition's
    sensations are the readings taken at exactly its two commanded states."""
    rng = np.random.default_rng(seed)
    p = Pairer(config())
    s = Stream(p)
    targets = []
    for o in outcomes:
        tg = rng.uniform(-1, 1, 2)
        targets.append(tg)
        if o == "ok":
            s.command(tg)
        elif o == "timeout":
            p.command(tg, s.t)
            s.run(s.pos, 1100, js=False)     # joint states stop: never settles
        elif o == "silent":
            s.command(tg, ms=600, scans=False)
        else:
            p.command(tg, s.t)
            s.run(tg, 40, scans=False)
            s.t += MS
            p.sensation(np.array([np.nan, 0, 0], np.float32), s.t, s.t)
            s.run(tg, 10)
    p.end()
    tr = p.pop_transitions()
    assert p.commands == len(outcomes) == p.samples_done
    assert p.attempted == len(outcomes) // 2 == p.valid + p.discarded
    assert sum(p.discards.values()) == p.discarded and set(p.discards) <= set(SAMPLE_FAILURES)
    expect_valid = sum(outcomes[2 * k] == outcomes[2 * k + 1] == "ok" for k in range(len(outcomes) // 2))
    assert len(tr) == p.valid == expect_valid
    for t in tr:
        np.testing.assert_array_equal(t.m_t, np.float32(targets[2 * t.index]))
        np.testing.assert_array_equal(t.s_t, s.scan_at(targets[2 * t.index]))
        np.testing.assert_array_equal(t.s_t1, s.scan_at(targets[2 * t.index + 1]))


def test_clean_ranges_and_images():
    r = clean_ranges([1.0, np.inf, -np.inf, np.nan], range_max=8.0)
    assert r[0] == 1 and r[1] == 8 and r[2] == 0 and np.isnan(r[3])
    assert clean_ranges([np.inf], 8.0, no_return=5.0)[0] == 5
    rgb = image_sensation(1, 2, "rgb8", 6, bytes([255, 0, 0, 0, 0, 255]))
    np.testing.assert_allclose(rgb, [1, 0, 0, 0, 0, 1])
    bgr = image_sensation(1, 2, "bgr8", 6, bytes([255, 0, 0, 0, 0, 255]))
    np.testing.assert_allclose(bgr, [0, 0, 1, 1, 0, 0])
    np.testing.assert_allclose(image_sensation(1, 2, "mono8", 2, bytes([0, 255])), [0, 1])
    f = np.array([0.1, 0.2, 0.3], "<f4")
    np.testing.assert_array_equal(image_sensation(1, 1, "32FC3", 12, f.tobytes()), f)
    with pytest.raises(ValueError, match="encoding='rgba8'"):
        image_sensation(1, 1, "rgba8", 4, bytes(4))
    with pytest.raises(ValueError, match="data=5 bytes"):
        image_sensation(1, 2, "rgb8", 6, bytes(5))


@pytest.mark.parametrize("path, value, match", [
    (("joints", "low"), [0.0], "joints.low"),
    (("joints", "high"), [-2.0, 1.0], r"joints.high\[0\]"),
    (("command", "type"), "effort", "command.type='effort'"),
    (("sensation", "size"), 0, "sensation.size=0"),
    (("settle", "timeout"), -1, "settle.timeout=-1"),
    (("settle", "position_tolerance"), [0.1, float("nan")], r"position_tolerance\[1\]"),
])
def test_config_errors_name_the_field_and_value(path, value, match):
    d = {"joints": {"names": NAMES, "low": [-1.0, -1.0], "high": [1.0, 1.0], "max_velocity": 10.0},
         "command": {"topic": "/c", "time_from_start": 0.1}, "sensation": {"topic": "/scan", "size": 3}}
    d.setdefault(path[0], {})[path[1]] = value
    with pytest.raises(RobotConfigError, match=match):
        robot_config_from_dict(d)
    with pytest.raises(RobotConfigError, match="colour"):
        robot_config_from_dict({**d, "colour": 1})


def test_probe_grid_is_regular_and_strictly_inside_the_limits():
    cfg = config(probe={"per_joint": 4})
    g = cfg.probe_grid()
    assert g.shape == (16, 2) and np.all(g > -1) and np.all(g < 1)
    np.testing.assert_allclose(sorted(set(g[:, 0])), [-0.75, -0.25, 0.25, 0.75])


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
