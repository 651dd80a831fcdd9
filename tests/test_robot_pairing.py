"""The pure pairing core on synthetic streams: settling, stamps, pairing 2k/2k+1, counts by reason."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from robot_cases import MS, NAMES, config
from sm_sim.robot import Pairer, RawImage, RobotConfigError, SAMPLE_FAILURES
from sm_sim.robot.pairing import FINISHED_KEPT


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


def test_a_reader_that_never_takes_the_finished_samples_keeps_only_the_last_few():
    """The offline pairing never read ``finished``: each sample's sensation stayed alive, 3.7 MB
    per 640x480 frame, so pairing a 1 GB camera bag peaked at 862 MB (now bounded)."""
    p = Pairer(config())
    s = Stream(p)
    rng = np.random.default_rng(0)
    for _ in range(3 * FINISHED_KEPT):
        s.command(rng.uniform(-0.9, 0.9, 2))
        p.warnings.append("a drift warning nobody reads")
    assert p.samples_done == 3 * FINISHED_KEPT and p.samples_ok > FINISHED_KEPT
    assert len(p.finished) == len(p.warnings) == FINISHED_KEPT
    assert p.finished[-1].index == 3 * FINISHED_KEPT - 1          # the newest are the ones kept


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
    assert not p.finished and p.busy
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


# ---------------------------------------------------------------------------------------------
# Streams as real drivers send them (issue 17): each of these failed on the bridge before.
class RealArm:
    """A synthetic arm with a real driver's habits: joint states every 2 ms (``velocity``: "given",
    "nan" as joint_state_broadcaster on position-only hardware, or "none"), optional encoder noise,
    optionally split into one message per joint; scans every 5 ms whose clock runs ``scan_skew_ns``
    ahead of the joint states'. Positions follow a smooth move of ``move_ms``."""

    def __init__(self, pairer: Pairer, velocity: str = "given", noise: float = 0.0, split: bool = False,
                 scan_skew_ns: int = 0, move_ms: int = 20, seed: int = 0, start=(0.0, 0.0)) -> None:
        self.p, self.t, self.move_ms = pairer, 10 * MS, move_ms
        self.velocity, self.noise, self.split, self.skew = velocity, noise, split, scan_skew_ns
        self.rng = np.random.default_rng(seed)
        self.pos = np.array(start, dtype=np.float64)

    @staticmethod
    def scan_at(pos):
        return np.array([pos[0], pos[1], pos[0] * pos[1] + 2.0], np.float32)

    def command(self, target, ms: int = 150):
        start, t_cmd = self.pos.copy(), self.t
        self.p.command(target, self.t)
        for _ in range(ms):
            self.t += MS
            a = min(1.0, (self.t - t_cmd) / (self.move_ms * MS))
            s = a * a * a * (10 - 15 * a + 6 * a * a)
            self.pos = start + s * (np.asarray(target, np.float64) - start)
            ms_now = self.t // MS
            if ms_now % 2 == 0:
                measured = self.pos + (self.rng.normal(0, self.noise, 2) if self.noise else 0.0)
                vel = {"given": [0.0, 0.0] if a >= 1 else list((np.asarray(target) - start) / (self.move_ms * 1e-3)),
                       "nan": [np.nan, np.nan], "none": []}[self.velocity]
                if self.split:
                    for j in (1, 0):
                        self.p.joint_state([NAMES[j]], [measured[j]], vel[j:j + 1], self.t, self.t)
                else:
                    self.p.joint_state(["gripper", "j2", "j1"], [0.5, measured[1], measured[0]],
                                       ([0.0, vel[1], vel[0]] if vel else []), self.t, self.t)
            if ms_now % 5 == 0:
                self.p.sensation(self.scan_at(self.pos), self.t + self.skew, self.t)


def _assert_no_mispairing(p: Pairer, targets) -> list:
    tr = p.pop_transitions()
    for t in tr:
        np.testing.assert_allclose(t.s_t, RealArm.scan_at(np.asarray(targets[2 * t.index])), atol=1e-5)
        np.testing.assert_allclose(t.s_t1, RealArm.scan_at(np.asarray(targets[2 * t.index + 1])), atol=1e-5)
    return tr


TARGETS = [[0.5, -0.5], [0.1, 0.2], [-0.7, 0.3], [0.9, 0.9], [0.0, -0.8], [-0.3, 0.6]]


def test_nan_velocities_mean_no_velocity_and_the_arm_still_settles():
    p = Pairer(config(settle={"settle_time": 0.02}))
    arm = RealArm(p, velocity="nan")
    for tg in TARGETS:
        arm.command(tg)
    assert p.rejected["invalid_joint_state"] == 0
    assert len(_assert_no_mispairing(p, TARGETS)) == 3 and p.samples_ok == 6


def test_noisy_encoders_settle_over_the_hold_window():
    """Noise of 0.5 mrad at 500 Hz: one finite difference is 0.35 rad/s, far over the threshold;
    over a 40 ms hold the slope is well under it."""
    p = Pairer(config(settle={"settle_time": 0.04, "velocity_threshold": 0.05}))
    arm = RealArm(p, velocity="none", noise=0.0005, seed=1)
    for tg in TARGETS:
        arm.command(tg)
    assert p.samples_ok == 6 and p.failures["timeout"] == 0
    assert len(_assert_no_mispairing(p, TARGETS)) == 3


def test_joints_split_over_several_messages_are_merged():
    p = Pairer(config(settle={"settle_time": 0.01}))
    arm = RealArm(p, split=True)
    for tg in TARGETS:
        arm.command(tg)
    assert p.rejected["joint_missing"] == 0 and p.samples_ok == 6
    assert len(_assert_no_mispairing(p, TARGETS)) == 3


def test_split_messages_that_never_meet_within_the_stamp_bound_are_joint_missing():
    p = Pairer(config(joint_states={"stamp_bound": 0.001}, settle={"settle_time": 0.0}))
    p.command([0.0, 0.0], 0)
    for ms in range(2, 1200, 4):       # j2 always 2 ms after j1: never within 1 ms
        p.joint_state(["j1"], [0.0], [0.0], ms * MS, ms * MS)
        p.joint_state(["j2"], [0.0], [0.0], (ms + 2) * MS, (ms + 2) * MS)
    assert p.samples_ok == 0 and p.failures["joint_missing"] == 1 and p.rejected["joint_missing"] > 100


def test_continuous_joint_near_pi_settles_by_the_shortest_angle():
    cfg = config(joints={"names": NAMES, "low": [-3.2, -1.0], "high": [3.2, 1.0], "max_velocity": 10.0,
                         "continuous": ["j1"]}, settle={"settle_time": 0.004, "timeout": 2.0})
    p = Pairer(cfg)
    p.command([3.14, 0.0], 0)
    for ms in range(2, 20, 2):          # the encoder reads -pi + 0.003 + small noise: 0.0046 rad away
        p.joint_state(NAMES, [-3.1386 + 1e-5 * (ms % 4), 0.0], [0.0, 0.0], ms * MS, ms * MS)
        p.sensation(np.ones(3, np.float32), ms * MS, ms * MS)
    assert p.samples_ok == 1
    np.testing.assert_allclose(p.finished[-1].motor, [3.14, 0.0])


def test_velocity_threshold_per_joint():
    cfg = config(settle={"velocity_threshold": [0.05, 0.5], "settle_time": 0.0})
    assert cfg.velocity_threshold.tolist() == [0.05, 0.5]
    p = Pairer(cfg)
    p.command([0.0, 0.0], 0)
    p.joint_state(NAMES, [0.0, 0.0], [0.0, 0.3], 1 * MS, 1 * MS)   # j2 at 0.3 rad/s: under its 0.5
    p.sensation(np.ones(3, np.float32), 2 * MS, 2 * MS)
    assert p.samples_ok == 1
    p.command([0.0, 0.0], 3 * MS)
    p.joint_state(NAMES, [0.0, 0.0], [0.3, 0.0], 4 * MS, 4 * MS)   # j1 at 0.3: over its 0.05
    p.sensation(np.ones(3, np.float32), 5 * MS, 5 * MS)
    assert p.samples_ok == 1


def test_clock_skew_never_pairs_a_reading_from_another_pose():
    """The scanner's clock 3 s ahead of the joint states': before, every sample was 'ok' with a
    frame taken on the way (one frame used for two commands). Now each fails as clock_skew."""
    p = Pairer(config(settle={"settle_time": 0.01}))
    arm = RealArm(p, scan_skew_ns=3_000_000_000)
    for tg in TARGETS:
        arm.command(tg)
    assert p.pop_transitions() == [] and p.samples_ok == 0
    assert p.failures["clock_skew"] == 6 and p.discards["clock_skew"] == 3
    assert "3.000 s ahead of the joint states'" in p.last_failure.detail
    assert "clock_skew" in p.diagnosis() and "stamp_source: arrival" in p.diagnosis()
    # the fix the diagnosis names: stamp the scans on arrival
    p = Pairer(config(settle={"settle_time": 0.01}, sensation={"stamp_source": "arrival"}))
    arm = RealArm(p, scan_skew_ns=3_000_000_000)
    for tg in TARGETS:
        arm.command(tg)
    assert p.samples_ok == 6 and len(_assert_no_mispairing(p, TARGETS)) == 3


def test_a_sensation_is_used_once_and_only_if_it_arrived_after_the_command():
    p = Pairer(config(settle={"settle_time": 0.0}, clock={"max_skew": 100.0}))
    p.joint_state(NAMES, [0.0, 0.0], [0, 0], 1 * MS, 1 * MS)
    p.sensation(np.full(3, 7, np.float32), 500 * MS, 2 * MS)        # stamped far ahead, arrives before any command
    p.command([0.0, 0.0], 3 * MS)
    p.joint_state(NAMES, [0.0, 0.0], [0, 0], 4 * MS, 4 * MS)        # settled at once
    assert p.samples_ok == 0                                        # the early frame is not this command's
    p.sensation(np.full(3, 1, np.float32), 600 * MS, 5 * MS)
    assert p.samples_ok == 1 and p.finished[-1].sensation[0] == 1
    p.command([0.0, 0.0], 6 * MS)
    p.joint_state(NAMES, [0.0, 0.0], [0, 0], 7 * MS, 7 * MS)
    assert p.samples_ok == 1                                        # frame 1 is not used twice
    p.tick(600 * MS)
    assert p.failures["sensation_missing"] == 1


def test_zero_stamps_are_named_and_stamp_source_arrival_fixes_them():
    p = Pairer(config(settle={"settle_time": 0.0}))
    p.command([0.0, 0.0], 0)
    for ms in range(1, 1200, 2):
        assert p.joint_state(NAMES, [0.0, 0.0], [0, 0], 0, ms * MS) == "zero_stamp"
    assert p.failures["zero_stamp"] == 1 and p.rejected["zero_stamp"] == 600
    assert "stamp_source: arrival" in p.diagnosis()
    p = Pairer(config(settle={"settle_time": 0.0}, joint_states={"stamp_source": "arrival"},
                      sensation={"stamp_source": "arrival"}))
    p.command([0.0, 0.0], 0)
    p.joint_state(NAMES, [0.0, 0.0], [0, 0], 0, 1 * MS)
    p.sensation(np.ones(3, np.float32), 0, 2 * MS)
    assert p.samples_ok == 1
    p = Pairer(config(settle={"settle_time": 0.0}))                # a sensor without stamps
    p.command([0.0, 0.0], 0)
    p.joint_state(NAMES, [0.0, 0.0], [0, 0], 1 * MS, 1 * MS)
    assert p.sensation(np.ones(3, np.float32), 0, 2 * MS) == "zero_stamp"
    p.tick(600 * MS)
    assert p.failures["zero_stamp"] == 1


def test_a_backlog_is_not_taken_for_clock_skew():
    """A starved bridge reads the reliable joint states seconds late while the best-effort scans
    arrive fresh: no clock disagrees, and no sample may fail as clock_skew."""
    p = Pairer(config(settle={"settle_time": 0.0, "timeout": 5.0}))
    t = 0
    for k in range(40):                    # 4 s of a good graph
        t += 100 * MS
        p.joint_state(NAMES, [0.0, 0.0], [0, 0], t, t + MS)
        p.sensation(np.ones(3, np.float32), t, t + MS)
    p.command([0.0, 0.0], t + 2 * MS)
    t += 100 * MS
    p.sensation(np.ones(3, np.float32), t + 10 * MS, t + 11 * MS)  # fresh
    p.joint_state(NAMES, [0.0, 0.0], [0, 0], t, t + 1500 * MS)     # 1.5 s late, settles
    assert p.samples_ok == 1 and p.failures["clock_skew"] == 0


def test_a_backlog_from_the_first_joint_state_on_is_not_taken_for_clock_skew():
    """A bridge starved from its start handles every joint state 0.4 s after it was taken while
    the best-effort scans come fresh: the least joint-state latency ever seen was the backlog, and
    every sample failed as clock_skew (a robot graph run beside busy loops). The time a message
    waited in the bridge after the middleware had it (its received_timestamp) is not latency."""
    def run(queued: int) -> Pairer:
        p = Pairer(config(settle={"settle_time": 0.0, "timeout": 5.0}))
        t = 1000 * MS
        for k in range(40):
            t += 50 * MS
            if k % 4 == 3:
                p.command([0.0, 0.0], t)
            p.joint_state(NAMES, [0.0, 0.0], [0, 0], t - 400 * MS, t, queued)   # handled 0.4 s late
            p.sensation(np.ones(3, np.float32), t - MS, t)                       # fresh
        return p
    control = run(0)
    assert control.failures["clock_skew"] == 10 and control.samples_ok == 0     # the backlog read as skew
    p = run(399 * MS)
    assert p.failures["clock_skew"] == 0 and p.samples_ok == 10, (dict(p.failures), p.samples_ok)
    assert p.latency["joint_states"].floor == MS


def test_latency_drift_warns():
    p = Pairer(config(clock={"latency_drift": 0.1, "max_skew": 10.0}))
    for ms in range(0, 30000, 10):
        lag = 0 if ms < 12000 else 300 * MS     # the sensor's clock steps back by 0.3 s
        p.sensation(np.ones(3, np.float32), ms * MS - lag, ms * MS)
    assert any("sensation latency (arrival - stamp) drifted by +0.300 s" in w for w in p.warnings)


def test_images_stay_raw_until_paired_and_the_buffer_is_bounded():
    h, w = 480, 640
    cfg = config(sensation={"type": "Image", "size": h * w * 3, "buffer_mb": 8},
                 settle={"settle_time": 0.05, "velocity_threshold": 0.05, "timeout": 10.0})
    p = Pairer(cfg)
    frame = lambda v: RawImage(h, w, "rgb8", w * 3, np.full(h * w * 3, v, np.uint8))  # noqa: E731
    p.command([0.5, 0.0], 0)
    peak = 0
    for k in range(1, 400):               # 4 s of a 100 Hz camera while the arm creeps inside the tolerance
        t = k * 10 * MS
        p.joint_state(NAMES, [0.5 - 0.009 + 0.00004 * k, 0.0], [0.1, 0.0], t, t)    # 0.1 rad/s: not still
        p.sensation(frame(k % 200), t, t)
        peak = max(peak, p.buffered_bytes)
    assert peak <= 8 << 20 and p.dropped_sensations > 0
    for k in range(400, 420):             # still: settles, and the next frame is decoded
        t = k * 10 * MS
        p.joint_state(NAMES, [0.5, 0.0], [0.0, 0.0], t, t)
        p.sensation(frame(255), t + MS, t + MS)
    assert p.samples_ok == 1 and p.finished[-1].sensation.dtype == np.float32
    assert p.finished[-1].sensation.shape == (h * w * 3,) and p.finished[-1].sensation[0] == 1.0
    assert p.buffered_bytes == 0     # nothing kept between samples
    # while the arm is outside the tolerance nothing is buffered at all
    p.command([-0.5, 0.0], 5 * 10**9)
    for k in range(1, 50):
        t = 5 * 10**9 + k * 10 * MS
        p.joint_state(NAMES, [0.0, 0.0], [1.0, 0.0], t, t)
        p.sensation(frame(1), t + MS, t + MS)
        assert p.buffered_bytes <= 3 * h * w * 3


def test_images_are_resized_when_paired():
    from sm_sim.robot.readings import resize_image
    img = np.arange(4 * 6 * 3, dtype=np.float32)
    out = resize_image(img, 4, 6, (3, 2)).reshape(2, 3, 3)
    np.testing.assert_allclose(out[0, 0], img.reshape(4, 6, 3)[:2, :2].mean(axis=(0, 1)))
    cfg = config(sensation={"type": "Image", "size": 3 * 2 * 3, "resize": [3, 2]})
    p = Pairer(cfg)
    p.command([0.0, 0.0], 0)
    p.joint_state(NAMES, [0.0, 0.0], [0.0, 0.0], 1 * MS, 1 * MS)
    p.joint_state(NAMES, [0.0, 0.0], [0.0, 0.0], 20 * MS, 20 * MS)
    raw = np.full(4 * 6 * 3, 255, np.uint8)
    p.sensation(RawImage(4, 6, "rgb8", 18, raw, 0, cfg.image_resize), 21 * MS, 21 * MS)
    assert p.samples_ok == 1 and p.finished[-1].sensation.shape == (18,) and np.all(p.finished[-1].sensation == 1)
    with pytest.raises(RobotConfigError, match=r"sensation.size=18: a 4x4 image"):
        config(sensation={"type": "Image", "size": 18, "resize": [4, 4]})


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(["given", "nan", "none"]), st.sampled_from([0.0, 0.0003]), st.booleans(),
       st.sampled_from([0, 2 * MS, -2 * MS, 3_000_000_000]), st.integers(0, 2**31 - 1))
def test_realistic_streams_never_mispair(velocity, noise, split, skew, seed):
    """Whatever mix of driver habits: every transition's sensations are the readings at its two
    commanded states (a reading from another pose is a failure, never a transition)."""
    rng = np.random.default_rng(seed)
    p = Pairer(config(settle={"settle_time": 0.04}))
    arm = RealArm(p, velocity=velocity, noise=noise, split=split, scan_skew_ns=skew, seed=seed)
    targets = [rng.uniform(-0.9, 0.9, 2) for _ in range(6)]
    for tg in targets:
        arm.command(tg)
    p.end()
    tr = _assert_no_mispairing(p, targets)
    assert p.attempted == 3 == p.valid + p.discarded
    if skew == 3_000_000_000:
        assert not tr and p.failures["clock_skew"] == 6
    else:
        assert len(tr) == 3, (p.failures, p.rejected)


def test_the_bridge_status_velocity_is_the_reported_one_or_the_finite_difference():
    """The status's velocities (what the explorer's hold starts from): a joint's reported velocity,
    or where it reports none (NaN), the difference of its last two positions over their stamps;
    made when read, so a joint state costs nothing for it."""
    p = Pairer(config())
    assert p.velocity is None
    p.joint_state(NAMES, [0.0, 1.0], [np.nan, 0.5], 1_000_000_000, 1_000_000_000)
    np.testing.assert_array_equal(p.velocity, [0.0, 0.5])            # one state: no difference yet
    p.joint_state(NAMES, [0.02, 1.1], [np.nan, 0.25], 1_010_000_000, 1_010_000_000)
    p.joint_state(list(reversed(NAMES)), [1.2, 0.05], [0.75, np.nan], 1_020_000_000, 1_020_000_000)
    np.testing.assert_allclose(p.velocity, [3.0, 0.75])               # (0.05 - 0.02) / 0.01 s; reported
    np.testing.assert_array_equal(p.pose, [0.05, 1.2])
