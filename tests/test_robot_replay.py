"""sm-replay --robot on bags that another writer made (the rosbags library, not our recorder).

A robot session is synthesised with the fake arm's pure physics (joints that take time to move,
joint states at 200 Hz with an extra joint in another order, scans at 100 Hz stamped by their own
clock, the tip position, an MMT-like scene) and written by ``rosbags`` both as a rosbag2 folder
(metadata.yaml + .mcap) and as one .mcap file. Replay must pair exactly the transitions the
session holds, each with the readings taken at its motor states, and train on them.
"""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("rosbags")
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from sm_learner.experiment.replay import main as replay_main, replay  # noqa: E402
from sm_sim import make_world  # noqa: E402
from sm_sim.robot import robot_config_from_dict  # noqa: E402
from sm_sim.robot.fake_arm import ArmMotion, SceneSchedule  # noqa: E402

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
NAMES = ["joint1", "joint2", "joint3"]
CONFIG = {"name": "session", "joints": {"names": NAMES, "low": [-3.0] * 3, "high": [3.0] * 3, "max_velocity": 200.0},
          "command": {"topic": "/arm_controller/joint_trajectory", "type": "trajectory", "time_from_start": 0.05},
          "sensation": {"topic": "/scan", "type": "LaserScan", "size": 10},
          "settle": {"position_tolerance": 0.01, "velocity_threshold": 0.05, "settle_time": 0.02,
                     "timeout": 1.0, "sensation_timeout": 0.5},
          "ground_truth": {"topic": "/tip_position", "held_out": 40}}
PAIRS = 120


def stamp(ns):
    return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def header(ns, frame=""):
    return T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame)


def synthesise(seed: int = 3):
    """(messages [(topic, type, log_ns, msg)], expected transitions [(m_t, m_t1, translation)])."""
    world = make_world("arm", 0, translation_amplitude=6.0)   # a robot's scene: the sensor mostly stays in
    scene = SceneSchedule(world, "MMT", seed, block_size=10)
    rng = np.random.default_rng(seed)
    motion = ArmMotion(np.zeros(3), 0.05)
    msgs, expected, t = [], [], 10**9
    for k in range(2 * PAIRS):
        target = rng.uniform(-3, 3, 3)
        scene.before_command(k)
        msgs.append(("/arm_controller/joint_trajectory", "trajectory_msgs/msg/JointTrajectory", t, T[
            "trajectory_msgs/msg/JointTrajectory"](header=header(0), joint_names=NAMES[::-1], points=[T[
                "trajectory_msgs/msg/JointTrajectoryPoint"](positions=target[::-1].copy(), velocities=np.zeros(0),
                                                             accelerations=np.zeros(0), effort=np.zeros(0),
                                                             time_from_start=T["builtin_interfaces/msg/Duration"](
                                                                 sec=0, nanosec=50_000_000))])))
        motion.command(target, t * 1e-9, 0.05)
        if k % 2:
            expected.append((last, target, scene.translation.copy()))
        last = target
        for step in range(1, 31):                          # 150 ms per command, 5 ms steps
            now = t + step * 5_000_000
            pos, vel = motion.state(now * 1e-9)
            js = T["sensor_msgs/msg/JointState"](header=header(now), name=["joint3", "gripper", "joint1", "joint2"],
                                                 position=np.array([pos[2], 0.01, pos[0], pos[1]]),
                                                 velocity=np.array([vel[2], 0.0, vel[0], vel[1]]), effort=np.zeros(0))
            msgs.append(("/joint_states", "sensor_msgs/msg/JointState", now + 300_000, js))
            if step % 2 == 0:
                s, valid = world.sense(pos[None], scene.translation)
                r = s[0] if valid[0] else np.full(10, np.nan, np.float32)
                scan = T["sensor_msgs/msg/LaserScan"](
                    header=header(now - 1_000_000, "laser"), angle_min=0.0, angle_max=5.65, angle_increment=0.628,
                    time_increment=0.0, scan_time=0.01, range_min=0.0, range_max=20.0,
                    ranges=np.asarray(r, np.float32), intensities=np.zeros(0, np.float32))
                # the scan is stamped 1 ms before it arrives, after a later joint state: stamps decide
                msgs.append(("/scan", "sensor_msgs/msg/LaserScan", now + 900_000, scan))
                p = world.sensor_position(pos[None])[0]
                msgs.append(("/tip_position", "geometry_msgs/msg/PointStamped", now + 400_000, T[
                    "geometry_msgs/msg/PointStamped"](header=header(now, "base"), point=T["geometry_msgs/msg/Point"](
                        x=float(p[0]), y=float(p[1]), z=0.0))))
        t += 150_000_000
    return msgs, expected, world


def write_rosbags(path, msgs, single_file: bool):
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for topic, type_name, _, _ in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, type_name, typestore=TS)
        for topic, type_name, ns, msg in msgs:
            w.write(conns[topic], ns, TS.serialize_cdr(msg, type_name))
    if single_file:
        (mcap,) = path.glob("*.mcap")
        out = path.parent / "session.mcap"
        shutil.move(mcap, out)
        shutil.rmtree(path)
        return out
    return path


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    base = tmp_path_factory.mktemp("robot_replay")
    msgs, expected, world = synthesise()
    folder = write_rosbags(base / "session_bag", msgs, single_file=False)
    single = write_rosbags(base / "tmp_bag", msgs, single_file=True)
    config = base / "robot.yaml"
    import yaml
    config.write_text(yaml.safe_dump(CONFIG))
    return folder, single, config, expected, world


def test_replay_pairs_an_independently_written_rosbag2_folder(session, tmp_path):
    folder, _, config, expected, world = session
    assert (folder / "metadata.yaml").exists() and list(folder.glob("*.mcap"))
    s = replay([folder], tmp_path / "out", steps=60, eval_every=30, progress=False, plots=False, threads=1,
               robot=str(config))
    pairing = s["bags"][0]["pairing"]
    valid_expected = [e for e in expected if all(world.sense(np.array([m]), e[2])[1][0] for m in e[:2])]
    assert pairing["commands"] == 2 * PAIRS and pairing["attempted"] == PAIRS
    assert pairing["valid"] == len(valid_expected) and pairing["discarded"] == PAIRS - len(valid_expected)
    assert pairing["discarded"] == pairing["discarded.invalid_reading"] > 0
    assert s["transitions"] == len(valid_expected) - 20 and s["probe_size"] == 40  # 20 pairs held out
    assert s["evaluated"] and 0 < s["Q_p"] < 1 and s["final_step"] == 60
    saved = json.loads((tmp_path / "out" / "replay_summary.json").read_text())
    assert saved["transitions"] == s["transitions"]


def test_single_mcap_gives_the_same_transitions_as_the_folder(session, tmp_path):
    from sm_sim.ros.robot_bag import pair_robot_bags

    folder, single, config, expected, world = session
    cfg = robot_config_from_dict(CONFIG)
    a, b = pair_robot_bags([folder], cfg), pair_robot_bags([single], cfg)
    np.testing.assert_array_equal(a.s_t, b.s_t)
    np.testing.assert_array_equal(a.m_t1, b.m_t1)
    # no mis-pairing: every sensation is the reading at its own motor state, in its pair's scene
    by_m = {np.float32(m_t).tobytes(): (m_t, m_t1, tr) for m_t, m_t1, tr in expected}
    for i in range(len(a.m_t)):
        m_t, m_t1, tr = by_m[a.m_t[i].tobytes()]
        np.testing.assert_array_equal(a.m_t1[i], np.float32(m_t1))
        np.testing.assert_allclose(a.s_t[i], world.sense(m_t[None], tr)[0][0], rtol=0, atol=1e-5)
        np.testing.assert_allclose(a.s_t1[i], world.sense(m_t1[None], tr)[0][0], rtol=0, atol=1e-5)
    rc = replay_main([str(single), "--robot", str(config), "--out", str(tmp_path / "cli"), "--steps", "20",
                      "--eval-every", "10", "--quiet", "--no-plots", "--threads", "1"])
    assert rc == 0


def test_missing_topic_is_a_clear_error(session, tmp_path, capsys):
    folder, _, _, _, _ = session
    config = tmp_path / "robot.yaml"
    import yaml
    config.write_text(yaml.safe_dump({**CONFIG, "sensation": {**CONFIG["sensation"], "topic": "/camera"}}))
    rc = replay_main([str(folder), "--robot", str(config), "--out", str(tmp_path / "x"), "--steps", "5", "--quiet"])
    assert rc == 2 and "no /camera topic" in capsys.readouterr().err


def test_sm_play_refuses_command_topics_unless_allowed(session, capsys):
    """Playing a robot session's bag onto a live graph drove the real arm: the command topic is
    now refused (before anything is published) unless --allow-commands."""
    from sm_msgs_py.play import main as play_main, play
    folder = session[0]
    with pytest.raises(ValueError, match=r"command topics \['/arm_controller/joint_trajectory'\].*--allow-commands"):
        play(str(folder))
    assert play_main([str(folder), "--topics", "/arm_controller/joint_trajectory", "/scan"]) == 2
    assert "would drive a live arm" in capsys.readouterr().err


def test_each_bag_given_is_its_own_session(session, tmp_path):
    """Two bags given together shared one pairer: a first half left at the end of one paired with
    the next bag's first command, and every pair after it was shifted. Now each bag is a session."""
    from sm_sim.ros.robot_bag import pair_robot_bags
    folder, _, _, expected, _ = session
    msgs, _, _ = synthesise()
    starts = [i for i, m in enumerate(msgs) if m[0] == "/arm_controller/joint_trajectory"]
    odd = write_rosbags(tmp_path / "odd_bag", msgs[: starts[3]], single_file=False)   # 3 commands: ends on a half
    cfg = robot_config_from_dict(CONFIG)
    two = pair_robot_bags([odd, folder], cfg)
    assert two.counters["sessions"] == 2 and two.counters["commands"] == 3 + 2 * PAIRS
    pairs = {np.float32(m_t).tobytes(): np.float32(m_t1) for m_t, m_t1, _ in expected}
    assert len(two.m_t) > 0
    for m_t, m_t1 in zip(two.m_t, two.m_t1):     # every transition is one of the session's own pairs
        np.testing.assert_array_equal(pairs[m_t.tobytes()], m_t1)


def test_robot_replay_streams_the_bag(session, tmp_path, monkeypatch):
    """The robot replay held every raw message of a bag in memory (a 20 GB camera bag ran out):
    now it streams through a short reorder window, so its peak does not grow with the bag."""
    import tracemalloc
    from sm_sim.ros.robot_bag import pair_robot_bags
    small = session[0]
    monkeypatch.setattr(__import__(__name__), "PAIRS", 360)
    msgs, _, _ = synthesise(seed=5)
    big = write_rosbags(tmp_path / "big_bag", msgs, single_file=False)
    size = lambda b: sum(f.stat().st_size for f in b.glob("*.mcap"))  # noqa: E731
    cfg = robot_config_from_dict(CONFIG)
    pair_robot_bags([small], cfg)     # warm: imports and message classes are not the bag's

    def peak(bag):
        tracemalloc.start()
        try:
            out = pair_robot_bags([bag], cfg)
            return out, tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    _, p_small = peak(small)
    out, p_big = peak(big)
    assert out.counters["commands"] == 2 * 360 and out.counters["attempted"] == 360
    # 3x the bag: held in memory before (the peak grew by about twice the bag's growth), now ~flat
    assert p_big - p_small < 0.25 * (size(big) - size(small)), (p_small, p_big, size(small), size(big))


@pytest.mark.integration
def test_sm_play_clock_publishes_the_bags_log_times(session, tmp_path):
    """Replayed sessions timed out on wall time: with --clock, /clock follows the bag."""
    import time
    import rclpy
    from rosgraph_msgs.msg import Clock
    from proc_util import reap, start
    folder = session[0]
    rclpy.init()
    node = rclpy.create_node("test_clock")
    seen: list[int] = []
    node.create_subscription(Clock, "/clock", lambda m: seen.append(m.clock.sec * 10**9 + m.clock.nanosec), 100)
    from geometry_msgs.msg import PointStamped
    node.create_subscription(PointStamped, "/tip_position", lambda m: None, 100)
    proc = start(["-m", "sm_msgs_py.play", str(folder), "--topics", "/tip_position", "--clock", "--rate", "20",
                  "--wait", "30"], tmp_path / "play.log")
    try:
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        for _ in range(20):
            rclpy.spin_once(node, timeout_sec=0.02)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        reap([proc])
    assert proc.returncode == 0, (tmp_path / "play.log").read_text()
    assert len(seen) > 100 and seen == sorted(seen)
    assert 10**9 <= seen[0] and seen[-1] <= 10**9 + 2 * PAIRS * 150_000_000 + 10**9   # the bag's log times


def test_offline_pairing_benchmark_runs_both_sides_and_pairs_its_bag(capsys):
    """scripts/bench_robot.py --offline, small: rosbags' baseline and our streamed pairing each in
    their own process, on a bag rosbags wrote; every command pair past the held-out set is paired."""
    import sys
    from proc_util import REPO
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import bench_robot
        assert bench_robot.main(["--offline", "140"]) == 0
    finally:
        sys.path.remove(str(REPO / "scripts"))
    out = capsys.readouterr().out
    assert "| baseline: rosbags reads and deserializes every message |" in out
    line = next(x for x in out.splitlines() if x.startswith("| sm-replay --robot's pairing"))
    assert line.rstrip().endswith("| 20 (skipped 0, {}) |"), line      # 70 pairs, the first 50 held out (100 states)
    assert "ratio (ours / rosbags):" in out


def _rough_session(path, commands: int = 80, seed: int = 7, split: float = 0.5, image: bool = False):
    """A session with what real drivers do to the streams: joint states split over two messages (one
    half sometimes lost), NaN positions, zero stamps, log times out of order by up to 30 ms, scans with
    inf and NaN rays, moves that outlast the next command. Returns the written messages in file order."""
    rng = np.random.default_rng(seed)
    out, start, target, t_cmd, dur = [], np.zeros(3), np.zeros(3), 0, 150e6
    events = sorted([(t, 0) for t in range(2_000_000, commands * 250_000_000, 2_000_000)]
                    + [(t, 1) for t in range(5_000_000, commands * 250_000_000, 5_000_000)]
                    + [(t, 2) for t in range(0, commands * 250_000_000, 250_000_000)])
    js = lambda ns, stamp, names, p, v: (  # noqa: E731
        "/joint_states", "sensor_msgs/msg/JointState", ns,
        T["sensor_msgs/msg/JointState"](header=header(stamp), name=names, position=np.array(p),
                                        velocity=np.array(v), effort=np.zeros(0)))
    for t, kind in events:
        a = min(1.0, (t - t_cmd) / dur)
        pos = start + a ** 3 * (10 - 15 * a + 6 * a * a) * (target - start)
        if kind == 2:
            start, target, t_cmd, dur = pos, rng.uniform(-0.9, 0.9, 3), t, (150e6 if rng.random() < 0.9 else 400e6)
            out.append(("/arm_controller/joint_trajectory", "trajectory_msgs/msg/JointTrajectory", t, T[
                "trajectory_msgs/msg/JointTrajectory"](header=header(0), joint_names=NAMES, points=[T[
                    "trajectory_msgs/msg/JointTrajectoryPoint"](positions=target.copy(), velocities=np.zeros(0),
                                                                 accelerations=np.zeros(0), effort=np.zeros(0),
                                                                 time_from_start=T["builtin_interfaces/msg/Duration"](
                                                                     sec=0, nanosec=150_000_000))])))
        elif kind == 0:
            q = pos + rng.normal(0, 2e-4, 3)
            if rng.random() < 0.01 * split:
                q[1] = np.nan
            ns, stamp = t + 300_000, (t if rng.random() > 0.01 * split else 0)   # now and then a zero header stamp
            if rng.random() < split:                                       # split in two
                out.append(js(ns, stamp, ["joint3", "gripper"], [q[2], 0.0], rng.normal(0, 1e-3, 2)))
                if rng.random() < 0.98:
                    out.append(js(ns + 50_000, stamp and stamp + 50_000, NAMES[:2], q[:2], [np.nan, np.nan]))
            else:
                out.append(js(ns, stamp, ["joint3", "gripper", "joint1", "joint2"], [q[2], 0.0, q[0], q[1]],
                              np.full(4, np.nan)))
        elif image:                  # a 4x3 rgb8 camera (now and then another size: invalid when paired)
            w = 4 if rng.random() > 0.02 else 5
            px = np.clip(128 + 100 * np.resize(pos, 3 * w * 3), 0, 255).astype(np.uint8)
            out.append(("/scan", "sensor_msgs/msg/Image", t + 1_000_000, T["sensor_msgs/msg/Image"](
                header=header(t - 2_000_000, "camera"), height=3, width=w, encoding="rgb8", is_bigendian=0,
                step=3 * w, data=px)))
            out.append(("/tip_position", "geometry_msgs/msg/PointStamped", t + 400_000, T[
                "geometry_msgs/msg/PointStamped"](header=header(t, "base"), point=T["geometry_msgs/msg/Point"](
                    x=float(pos[0]), y=float(pos[1]), z=0.0))))
        else:
            r = (1.0 + pos.sum() + np.arange(10)).astype(np.float32)
            r[rng.integers(10)] = rng.choice([np.inf, np.nan, 5.0], p=[0.03, 0.02, 0.95])
            out.append(("/scan", "sensor_msgs/msg/LaserScan", t + 1_000_000, T["sensor_msgs/msg/LaserScan"](
                header=header(t - 2_000_000, "laser"), angle_min=0.0, angle_max=5.65, angle_increment=0.628,
                time_increment=0.0, scan_time=0.005, range_min=0.0, range_max=20.0, ranges=r,
                intensities=np.zeros(0, np.float32))))
            out.append(("/tip_position", "geometry_msgs/msg/PointStamped", t + 400_000, T[
                "geometry_msgs/msg/PointStamped"](header=header(t, "base"), point=T["geometry_msgs/msg/Point"](
                    x=float(pos[0]), y=float(pos[1]), z=0.0))))
    out = [(tp, ty, max(1, ns + int(rng.integers(-30_000_000, 30_000_000))) if rng.random() < 0.05 else ns, m)
           for tp, ty, ns, m in out]
    write_rosbags(path, out, single_file=False)
    return out


@pytest.mark.parametrize("split, image", [(0.5, False), (0.001, False), (0.001, True)])
def test_the_streamed_pairing_equals_the_pairer_fed_every_message_in_log_time_order(tmp_path, split, image):
    """What the offline path's speed work must keep (issue 22): its reorder window, its own CDR
    readers and its feeding give exactly what the pairing core gives when fed every message of the
    bag in log-time order, each decoded by rosbags: the same transitions, bit for bit, and the
    same counters, on a session with split, lost, invalid and late messages."""
    from sm_msgs_py import cdr
    from sm_sim.robot import HeldOut, Pairer
    from sm_sim.ros import robot_io
    from sm_sim.ros.robot_bag import pair_robot_bags
    sensation = {"topic": "/scan", "type": "Image", "size": 36} if image else CONFIG["sensation"]
    cfg = robot_config_from_dict({**CONFIG, "sensation": sensation,
                                  "ground_truth": {"topic": "/tip_position", "held_out": 10}})
    msgs = _rough_session(tmp_path / "rough", split=split, image=image)
    got = pair_robot_bags([tmp_path / "rough"], cfg)
    (report,) = got.bags     # half the joint states split (or NaN, or zero-stamped): one by one; few: mostly batched
    assert (report["batched"] > 0.6 * sum(report["messages"].values())) == (split < 0.1 and not image)  # images: one by one
    ref = Pairer(cfg)
    ns_of = lambda h: h.stamp.sec * 10**9 + h.stamp.nanosec  # noqa: E731
    for topic, _, log, m in sorted(msgs, key=lambda x: x[2]):   # stable: equal log times keep file order
        if topic == "/arm_controller/joint_trajectory":
            index = {n: i for i, n in enumerate(m.joint_names)}
            ref.command(np.array([m.points[-1].positions[index[n]] for n in NAMES]), log)
        elif topic == "/joint_states":
            ref.joint_state(list(m.name), np.array(m.position), np.array(m.velocity), ns_of(m.header), log)
        elif topic == "/scan" and image:
            frame = cdr.ImageData(ns_of(m.header), m.header.frame_id, m.height, m.width, m.encoding, m.is_bigendian,
                                  m.step, m.data)
            values, stamp, _ = robot_io.sensation_values(frame, cfg)
            ref.sensation(values, stamp, log)
        elif topic == "/scan":
            scan = cdr.LaserScanData(ns_of(m.header), m.header.frame_id, m.angle_min, m.angle_max, m.angle_increment,
                                     m.time_increment, m.scan_time, m.range_min, m.range_max, m.ranges, m.intensities)
            values, stamp, _ = robot_io.sensation_values(scan, cfg)
            ref.sensation(values, stamp, log)
        else:
            ref.ground_truth(np.array([m.point.x, m.point.y, m.point.z]), ns_of(m.header), log)
    ref.end()
    held = HeldOut(cfg.ground_truth.held_out)           # the first samples' states are the probe set
    want = [t for t in ref.pop_transitions() if t.p_t is not None and t.p_t1 is not None and not held.take(t)]
    counters = {k: v for k, v in got.counters.items() if k not in ("sessions", "held_out_states")}
    assert counters == ref.counters()
    assert ref.counters()["rejected.stamp_backwards"] > 50 and ref.counters()["failed.preempted"] > 3
    assert ref.counters()["rejected.invalid_reading"] > (0 if image else 10) and ref.counters()["rejected.zero_stamp"] >= (10 if split > 0.1 else 0)
    assert len(want) == len(got.m_t) > 15
    for field in ("m_t", "s_t", "m_t1", "s_t1"):
        assert np.stack([getattr(t, field) for t in want]).astype(np.float32).tobytes() == getattr(got, field).tobytes()


def test_a_command_outside_the_limits_is_skipped_naming_its_joint_and_loses_nothing_else(tmp_path):
    """A recorded command beyond the config's joint limits is no sample: it is reported skipped
    (bag, topic, its place among the commands, the joint and the limits), as the bridge refuses it
    live, and the rest of the bag still pairs (batched)."""
    from sm_sim.ros.robot_bag import pair_robot_bags
    cfg = robot_config_from_dict({**CONFIG, "ground_truth": {"topic": "/tip_position", "held_out": 10}})
    msgs = _rough_session(tmp_path / "clean", commands=60, split=0.001)
    cmds = [k for k, m in enumerate(msgs) if m[0] == "/arm_controller/joint_trajectory"]
    topic, type_name, ns, m = msgs[cmds[7]]
    m.points[-1].positions[1] = 4.5                               # joint2 beyond its high limit of 3.0
    write_rosbags(tmp_path / "out", msgs, single_file=False)
    clean = pair_robot_bags([tmp_path / "clean"], cfg)
    got = pair_robot_bags([tmp_path / "out"], cfg)
    (skip,) = got.skipped
    assert (skip["topic"], skip["index"], skip["log_time_ns"], skip["field"]) == (topic, 7, ns, "command[joint2]")
    assert "4.5" in skip["reason"] and "outside the configured limits [-3.0, 3.0]" in skip["reason"]
    assert got.bags[0]["batched"] > 0.6 * sum(got.bags[0]["messages"].values())
    assert len(clean.m_t) - 1 <= len(got.m_t) <= len(clean.m_t) and len(got.m_t) > 8
