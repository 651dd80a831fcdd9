"""Command-free pairing (``segmentation: stillness``): each rest of the arm is a sample.

A teleoperation session or an arm driven through MoveIt has no command the bridge sees: only
joint states and a sensor. The pairer finds the rests (the same hold test as a command's settling:
within ``position_tolerance`` of one pose and still over ``settle_time``), takes the mean pose
over the hold as the motor state and the first sensation stamped during the rest as its sensation;
rests 2k and 2k+1 form a transition. Tested on the pure pairer, on a bag written by another writer
(the ``rosbags`` library) of an arm that moves and rests with position-only joint states (NaN
velocities) and rests too short for the sensor (which must fail, never mis-pair), and on the live
bridge process with no command topic at all.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from sm_sim import make_world
from sm_sim.robot import Pairer, RobotConfigError, robot_config_from_dict
from sm_sim.robot.fake_arm import ArmMotion

NAMES = ["joint1", "joint2", "joint3"]
CONFIG = {"name": "teleop", "segmentation": "stillness",
          "joints": {"names": NAMES, "low": [-3.0] * 3, "high": [3.0] * 3},
          "joint_states": {"topic": "/joint_states", "stamp_bound": 0.001},
          "sensation": {"topic": "/scan", "type": "LaserScan", "size": 10},
          "settle": {"position_tolerance": 0.01, "velocity_threshold": 0.05, "settle_time": 0.05,
                     "sensation_timeout": 0.5},
          "ground_truth": {"topic": "/tip_position", "held_out": 4}}


def cfg_of(**over):
    return robot_config_from_dict({**CONFIG, **over})


# ---------------------------------------------------------------------------- config
def test_stillness_config_needs_no_command_and_measures_the_motor_state():
    cfg = cfg_of()
    assert cfg.segmentation == "stillness" and cfg.motor_state == "measured" and cfg.command_topic == ""
    assert cfg.max_velocity is None                      # nothing is commanded: no limits needed
    with pytest.raises(RobotConfigError, match=r"motor_state.*'command'.*must be measured"):
        cfg_of(motor_state="command")
    with pytest.raises(RobotConfigError, match=r"segmentation.*'rests'.*command, stillness"):
        cfg_of(segmentation="rests")
    # the command mode still requires the limits (it drives the arm)
    with pytest.raises(RobotConfigError, match="joints.max_velocity"):
        robot_config_from_dict({**CONFIG, "segmentation": "command",
                                "command": {"topic": "/c", "type": "trajectory"}})


# ---------------------------------------------------------------------------- the pure pairer
class Stream:
    """Joint states (position only: NaN velocities, split over two messages) and scans, fed in arrival order."""

    def __init__(self, pairer: Pairer, split: bool = True) -> None:
        self.p, self.t, self.split = pairer, 10**9, split

    def js(self, pos) -> None:
        self.t += 5_000_000
        pos = list(map(float, pos))
        nan = [math.nan] * 3
        if self.split:        # joint1 in one message, joint2 and joint3 in another, same stamp
            self.p.joint_state(["joint1"], pos[:1], nan[:1], self.t, self.t)
            self.p.joint_state(["joint3", "joint2"], [pos[2], pos[1]], nan[:2], self.t, self.t + 1)
        else:
            self.p.joint_state(NAMES, pos, nan, self.t, self.t)

    def scan(self, pos) -> None:
        self.p.sensation(reading(pos), self.t, self.t + 2)

    def rest(self, pos, n=30, scan_every=4) -> None:
        for k in range(n):
            self.js(pos)
            if k % scan_every == 0:
                self.scan(pos)

    def move(self, a, b, n=20) -> None:
        for k in range(1, n + 1):
            pos = np.asarray(a) + (np.asarray(b) - np.asarray(a)) * k / n
            self.js(pos)
            if k % 4 == 0:
                self.scan(pos)


def reading(pos) -> np.ndarray:
    """A reading that names its pose (first three values) exactly."""
    pos = np.asarray(pos, np.float32)
    return np.concatenate([pos, np.full(7, 2.0, np.float32)])


def test_rests_are_samples_and_consecutive_rests_are_pairs():
    p = Pairer(cfg_of(ground_truth=None))
    s = Stream(p)
    poses = [[0.1, 0.2, 0.3], [1.0, -1.0, 0.5], [-0.5, 0.4, 2.0], [0.0, 0.0, 0.0], [2.0, 1.0, -2.0]]
    for a, b in zip(poses, poses[1:] + [poses[-1]]):
        s.rest(a)
        if a != b:
            s.move(a, b)
    p.end()
    out = p.pop_transitions()
    assert p.rests == 5 and p.samples_ok == 5 and p.attempted == 2 and p.valid == 2 and len(out) == 2
    for t, (a, b) in zip(out, [(poses[0], poses[1]), (poses[2], poses[3])]):
        np.testing.assert_allclose(t.m_t, a, atol=1e-6)
        np.testing.assert_allclose(t.m_t1, b, atol=1e-6)
        np.testing.assert_array_equal(t.s_t[:3], np.float32(t.m_t))   # the reading taken at that rest
        np.testing.assert_array_equal(t.s_t1[:3], np.float32(t.m_t1))
    assert p.commands == 0 and p.rejected.total() == 0


def test_a_pause_shorter_than_the_hold_is_no_rest_and_a_rest_left_before_its_reading_fails_as_moved():
    p = Pairer(cfg_of(ground_truth=None))
    s = Stream(p, split=False)
    a, b, c = [0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [-1.0, 0.5, 0.0]
    s.rest(a)
    s.move(a, b)
    s.rest(b, n=5, scan_every=100)        # 25 ms < settle_time: not a rest
    s.move(b, c)
    s.rest(c, n=14, scan_every=100)       # a rest (70 ms) with no scan in it
    p.sensation(reading(c), s.t + 1_000_000, s.t + 1_000_000)   # stamped after the last joint state: waits...
    s.move(c, a)                          # ...which is outside: the arm had moved on
    s.rest(a)
    p.end()
    assert p.rests == 3 and p.failures["moved"] == 1 and p.samples_ok == 2, p.counters()
    assert p.attempted == 1 and p.discarded == 1 and p.discards["moved"] == 1 and not p.pop_transitions()
    assert p.samples_done == p.rests


def test_noisy_encoders_and_continuous_joints_rest():
    cfg = cfg_of(ground_truth=None, joints={**CONFIG["joints"], "continuous": ["joint3"],
                                            "low": [-3.0, -3.0, -math.pi], "high": [3.0, 3.0, math.pi]})
    p = Pairer(cfg)
    s = Stream(p, split=False)
    rng = np.random.default_rng(0)
    for centre in ([0.5, 0.5, math.pi - 0.001], [-0.5, 1.0, 0.2]):
        for k in range(40):
            pos = np.asarray(centre) + rng.normal(0, 0.0005, 3)
            pos[2] = (pos[2] + math.pi) % (2 * math.pi) - math.pi     # wraps around +-pi while resting
            s.js(pos)
        s.move(centre, [0.0, 0.0, 0.0], n=10)
    p.end()
    assert p.rests == 2 and p.failures["moved"] == 2   # no scan during either rest: both found, then failed
    assert abs(abs(p.finished[0].motor[2]) - math.pi) < 0.005        # the shortest-angle mean, not ~0


# ---------------------------------------------------------------------------- a bag another writer wrote
rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
RESTS = 60


def _header(ns, frame=""):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id=frame)


def teleop_session(seed: int = 4):
    """A teleoperated arm: smooth moves of random length between rests of random length (some
    shorter than a scan period after the hold), joint states at 200 Hz with NaN velocities and an
    extra joint, scans at 25 Hz on their own clock, the tip position at 100 Hz. No command topic."""
    world = make_world("arm", 0)
    rng = np.random.default_rng(seed)
    motion = ArmMotion(np.zeros(3), 0.3)
    msgs, rests = [], []
    translation = np.zeros(2)
    js_period, scan_period = 5_000_000, 40_000_000
    clock = {"t": 10**9, "scan": 10**9 + 3_000_000}

    def emit_until(end: int) -> None:
        t, next_scan = clock["t"], clock["scan"]
        while t < end:
            t += js_period
            pos, _ = motion.state(t * 1e-9)
            msgs.append(("/joint_states", "sensor_msgs/msg/JointState", t + 400_000, T["sensor_msgs/msg/JointState"](
                header=_header(t), name=["joint3", "gripper", "joint1", "joint2"],
                position=np.array([pos[2], 0.02, pos[0], pos[1]]), velocity=np.full(4, np.nan), effort=np.zeros(0))))
            if t % 10_000_000 == 0:
                p = world.sensor_position(pos[None])[0]
                msgs.append(("/tip_position", "geometry_msgs/msg/PointStamped", t + 300_000,
                             T["geometry_msgs/msg/PointStamped"](header=_header(t, "base"), point=T[
                                 "geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=0.0))))
            while next_scan <= t:
                spos, _ = motion.state(next_scan * 1e-9)
                sv, valid = world.sense(spos[None], translation)
                r = sv[0] if valid[0] else np.full(10, 19.0, np.float32)
                scan = T["sensor_msgs/msg/LaserScan"](
                    header=_header(next_scan, "laser"), angle_min=0.0, angle_max=5.65, angle_increment=0.628,
                    time_increment=0.0, scan_time=0.04, range_min=0.0, range_max=20.0,
                    ranges=np.asarray(r, np.float32), intensities=np.zeros(0, np.float32))
                scan.pose = spos            # for the test's check only (not serialised)
                msgs.append(("/scan", "sensor_msgs/msg/LaserScan", next_scan + 1_500_000, scan))
                next_scan += scan_period
        clock["t"], clock["scan"] = t, next_scan

    emit_until(clock["t"] + 200_000_000)          # at rest at the start: a rest too
    for k in range(RESTS):
        target = rng.uniform(-2.5, 2.5, 3)
        motion.command(target, clock["t"] * 1e-9, float(rng.uniform(0.2, 0.5)), smooth=True)
        arrive = int((motion.t0 + motion.duration) * 1e9)
        short = k % 5 == 4
        rest_ns = int(rng.uniform(0.035, 0.05) * 1e9) if short else int(rng.uniform(0.15, 0.4) * 1e9)
        rests.append((target, short))
        emit_until(arrive + rest_ns)
    msgs.sort(key=lambda m: m[2])
    return msgs, rests, world


def write_bag(path, msgs):
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for topic, type_name, ns, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, type_name, typestore=TS)
            w.write(conns[topic], ns, TS.serialize_cdr(msg, type_name))
    return path


@pytest.fixture(scope="module")
def teleop_bag(tmp_path_factory):
    msgs, rests, world = teleop_session()
    scans = {}                      # reading -> the arm's true pose at the scan's stamp
    for topic, _, _, msg in msgs:
        if topic == "/scan":
            scans.setdefault(np.asarray(msg.ranges, np.float32).tobytes(), msg.pose)
    return write_bag(tmp_path_factory.mktemp("teleop") / "teleop_bag", msgs), rests, world, scans


def test_a_command_free_bag_pairs_its_rests_without_mis_pairing(teleop_bag):
    from sm_sim.ros.robot_bag import pair_robot_bags
    bag, rests, world, scans = teleop_bag
    out = pair_robot_bags([bag], cfg_of())
    c = out.counters
    long_rests = sum(not short for _, short in rests)
    # every rest is found (the first pose at rest at the start is one too), and every one is a sample
    assert c["rests"] == RESTS + 1 and c["commands"] == 0, c
    assert c["samples_done"] == c["rests"] == c["samples_ok"] + sum(c[f"failed.{k}"] for k in
                                                                     ("moved", "sensation_missing", "invalid_reading",
                                                                      "ground_truth_missing", "clock_skew"))
    assert c["samples_ok"] >= long_rests and c["failed.moved"] >= 1, c    # short rests: some left before a scan
    assert c["attempted"] == c["rests"] // 2 and c["valid"] + c["discarded"] == c["attempted"]
    assert c["discarded"] == c["discarded.moved"] + c["discarded.sensation_missing"]
    assert len(out.m_t) + c["held_out_states"] // 2 == c["valid"] and c["held_out_states"] == 4
    assert c["rejected_messages"] == 0
    # no mis-pairing: each motor state is a rest the arm made (the mean over the hold, which may
    # begin on the last slow creep of the approach: within the tolerance), and each sensation a
    # reading the scanner took while the arm was within the tolerance of that motor state
    targets = np.array([r[0] for r in rests] + [np.zeros(3)])
    for m, s in ((out.m_t, out.s_t), (out.m_t1, out.s_t1)):
        for mi, si in zip(m, s):
            d = np.max(np.abs(targets - mi), axis=1)
            assert d.min() < 0.01 and np.sort(d)[1] > 0.1, mi      # one rest, and only one, is this close
            taken_at = scans[np.asarray(si, np.float32).tobytes()]   # the arm's true pose when it was taken
            assert np.max(np.abs(taken_at - mi)) <= 0.01, (taken_at, mi)
            sv, valid = world.sense(taken_at[None], np.zeros(2))
            np.testing.assert_allclose(si, sv[0] if valid[0] else np.full(10, 19.0), rtol=0, atol=1e-6)
    # the held-out states' positions are the tip at those rests (within what the joint tolerance moves it)
    np.testing.assert_allclose(out.probe_position, world.sensor_position(out.probe_motor.astype(np.float64)),
                               atol=0.05)


def test_sm_replay_robot_trains_on_a_command_free_bag(teleop_bag, tmp_path):
    import yaml
    from sm_learner.experiment.replay import main as replay_main
    bag = teleop_bag[0]
    config = tmp_path / "teleop.yaml"
    config.write_text(yaml.safe_dump(CONFIG))
    rc = replay_main([str(bag), "--robot", str(config), "--out", str(tmp_path / "out"), "--steps", "10",
                      "--eval-every", "10", "--quiet", "--no-plots", "--threads", "1"])
    assert rc == 0
    import json
    s = json.loads((tmp_path / "out" / "replay_summary.json").read_text())
    assert s["transitions"] > 0 and s["bags"][0]["pairing"]["rests"] == RESTS + 1


# ---------------------------------------------------------------------------- the live bridge
BRIDGE_CONFIG = """
name: teleop_arm
segmentation: stillness
joints: {names: [shoulder, elbow], low: [-1.0, -1.0], high: [1.0, 1.0]}
joint_states: {topic: /teleop/joint_states}
sensation: {topic: /teleop/scan, type: LaserScan, size: 3}
settle: {position_tolerance: 0.01, velocity_threshold: 0.05, settle_time: 0.02, sensation_timeout: 2.0}
probe: {per_joint: 2}
transitions_per_message: 1
"""


@pytest.mark.integration
def test_live_bridge_pairs_rests_with_no_command(tmp_path):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState, LaserScan
    from std_msgs.msg import Float32MultiArray

    from proc_util import reap, start
    from sm_msgs_py import codecs, topics
    from sm_sim.ros import robot_io

    config = tmp_path / "robot.yaml"
    config.write_text(BRIDGE_CONFIG)
    proc = start(["-m", "sm_sim.nodes.robot", "--ros-args", "-p", f"config:={config}"], tmp_path / "robot.log")
    rclpy.init()
    node = rclpy.create_node("test_teleop")
    status: dict = {}
    rows: list = []
    node.create_subscription(DiagnosticArray, topics.SIMULATOR_STATUS.name,
                             lambda m: status.update(codecs.decode_metrics(m)), topics.SIMULATOR_STATUS.qos)
    node.create_subscription(Float32MultiArray, topics.TRANSITIONS.name,
                             lambda m: rows.append(codecs.decode_transitions(m, 2, 3)), topics.STREAM_QOS)
    js = node.create_publisher(JointState, "/teleop/joint_states", topics.COMMAND_QOS)
    scan = node.create_publisher(LaserScan, "/teleop/scan", topics.COMMAND_QOS)

    def spin(pred, timeout=30.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not pred():
            rclpy.spin_once(node, timeout_sec=0.02)
        return pred()

    clock = [10**9]

    def tick():
        clock[0] += 5_000_000
        return clock[0]

    poses = [[0.1, 0.2], [0.5, -0.3], [-0.4, 0.6], [0.8, 0.8]]
    try:
        assert spin(lambda: node.count_subscribers("/teleop/joint_states") >= 1 and node.count_subscribers(
            "/teleop/scan") >= 1 and status, 90), (tmp_path / "robot.log").read_text()
        assert "segmentation: stillness" in (tmp_path / "robot.log").read_text()
        last = poses[0]
        for i, pose in enumerate(poses):
            for k in range(1, 6):          # the move (no command anywhere: a teleoperated arm)
                js.publish(robot_io.encode_joint_state(["shoulder", "elbow"], np.add(last, np.subtract(pose, last) * k / 5),
                                                       [math.nan, math.nan], tick()))
            for k in range(8):             # the rest: 40 ms of joint states, then a scan, then one more state
                js.publish(robot_io.encode_joint_state(["shoulder", "elbow"], pose, [math.nan, math.nan], tick()))
            scan.publish(robot_io.encode_scan([pose[0], pose[1], 2.0], tick(), range_max=9.0))
            js.publish(robot_io.encode_joint_state(["shoulder", "elbow"], pose, [math.nan, math.nan], tick()))
            assert spin(lambda: status.get("samples_done", 0) > i), (status, (tmp_path / "robot.log").read_text())
            last = pose
        assert spin(lambda: sum(len(r) for r in rows) >= 2)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        reap([proc])
    assert status["rests"] == 4 and status["samples_ok"] == 4 and status["received_commands"] == 0
    assert status["attempted"] == 2 and status["valid"] == 2 and status["discarded"] == 0
    m_t = np.concatenate([r.m_t for r in rows])
    s_t = np.concatenate([r.s_t for r in rows])
    m_t1 = np.concatenate([r.m_t1 for r in rows])
    s_t1 = np.concatenate([r.s_t1 for r in rows])
    np.testing.assert_allclose(m_t, [poses[0], poses[2]], atol=1e-6)
    np.testing.assert_allclose(m_t1, [poses[1], poses[3]], atol=1e-6)
    np.testing.assert_allclose(s_t[:, :2], m_t, atol=1e-6)        # each reading is its own rest's
    np.testing.assert_allclose(s_t1[:, :2], m_t1, atol=1e-6)
