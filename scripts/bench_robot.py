"""Benchmark: the robot bridge's pairing throughput against sm-fake-arm at its fastest.

Two measurements in one run, on the same machine:

* baseline, the fake arm's own command rate: commands published at it as fast as a reliable
  publisher goes (no waiting for anything), counted by the arm itself (its ``commands`` counter on
  /diagnostics) over the same wall time;
* the bridge: sm-launch --robot with the fake arm (settle time 1 ms, moves of 1 ms, joint states and
  scans at RATE (500 Hz), an MM scene), recorder, bridge and explorer (one command in flight). Reported:
  commands/s and transitions/s between the first and last command in the bag, and the number of
  mis-paired transitions (a transition whose sensations are not the arm world's readings at its two
  motor states; goal 0).

``--core``: the pure pairing core alone (no ROS), on a synthetic arm: the CPU share it needs for
joint states at 500 Hz and at 1 kHz (a Franka's rate) with a 200 Hz scan, and with a 640x480 RGB
camera at 30 Hz, with the peak of the bytes it buffers (the bridge's sensation memory).

``--camera``: a live bridge process fed a 640x480 RGB camera at 30 Hz, joint states at 500 Hz and a
command every 1 s by this script; reports the bridge's resident memory (VmRSS, its peak VmHWM)
and CPU share over the run, and the samples it paired.

``--offline``: offline pairing (``sm-replay --robot``'s core, streamed) of a session bag written by
an independent writer (rosbags): joint states at 500 Hz, scans and tip positions at 200 Hz, a command
every 0.25 s; against the baseline of rosbags reading and deserializing the same messages. Each side
runs in its own process, which reports its CPU seconds and peak memory. ``--offline-camera`` does the
same with a 640x480 RGB camera at 30 Hz in place of the scan (about 1 GB at the default length).

``python scripts/bench_robot.py [--transitions N] [--quick] [--core] [--camera S] [--offline N] [--offline-camera N]``;
prints one table.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CONFIG = """
name: fake_arm
joints: {names: [joint1, joint2, joint3], low: [-3.1, -3.1, -3.1], high: [3.1, 3.1, 3.1], max_velocity: 10000.0}
command: {topic: /arm_controller/joint_trajectory, type: trajectory, time_from_start: 0.001}
sensation: {topic: /scan, type: LaserScan, size: 10}
settle: {position_tolerance: 0.01, velocity_threshold: 0.05, settle_time: 0.001, timeout: 5.0, sensation_timeout: 2.0}
transitions_per_message: 50
"""
RATE = 500.0


def fake_arm_command_rate(seconds: float, tmp: Path) -> float:
    """Commands/s the fake arm itself takes in when flooded (its own counter)."""
    from sm_msgs_py import codecs, ros_env, topics
    domain = ros_env.claim_domain_id()
    env = ros_env.child_env(domain)
    ros_env.configure(os.environ, domain)
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from trajectory_msgs.msg import JointTrajectory

    from sm_sim.ros import robot_io
    arm = subprocess.Popen([sys.executable, "-m", "sm_sim.nodes.fake_arm", "--ros-args", "-p", "move_time:=0.001",
                            "-p", f"joint_state_rate:={RATE}", "-p", f"scan_rate:={RATE}"],
                           env=env, stdout=open(tmp / "arm_flood.log", "wb"), stderr=subprocess.STDOUT,
                           start_new_session=True)
    rclpy.init()
    node = rclpy.create_node("bench_flood")
    seen: list[tuple[float, float]] = []

    def on_diag(msg):
        for s in msg.status:
            if s.name == "sm_fake_arm":
                seen.append((time.monotonic(), float(codecs.decode_metrics(msg, "sm_fake_arm")["commands"])))

    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, on_diag, topics.DIAGNOSTICS.qos)
    pub = node.create_publisher(JointTrajectory, "/arm_controller/joint_trajectory", topics.COMMAND_QOS)
    rng = np.random.default_rng(0)
    try:
        deadline = time.monotonic() + 60
        while (pub.get_subscription_count() == 0 or not seen) and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        start_count = seen[-1][1]
        t0 = time.monotonic()
        sent = 0
        while time.monotonic() - t0 < seconds:
            pub.publish(robot_io.encode_command(rng.uniform(-3, 3, 3), ["joint1", "joint2", "joint3"], "trajectory",
                                                0.001))
            sent += 1
            rclpy.spin_once(node, timeout_sec=0)
        t_end = time.monotonic()
        n0 = len(seen)
        while len(seen) < n0 + 2 and time.monotonic() < t_end + 5:  # the arm's next counters
            rclpy.spin_once(node, timeout_sec=0.05)
        taken = seen[-1][1] - start_count
        return taken / (t_end - t0), sent / (t_end - t0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        arm.send_signal(2)
        arm.wait(10)


def bridge_run(transitions: int, tmp: Path) -> dict:
    from sm_msgs_py import codecs, ros_env, topics
    from sm_msgs_py.bag import BagReader
    from sm_sim import make_world

    cfg = tmp / "robot.yaml"
    cfg.write_text(CONFIG)
    run_dir = tmp / "run"
    env = ros_env.child_env(None)
    env["ROS_DOMAIN_ID"] = str(ros_env.claim_domain_id())  # private, exported: a robot run takes the environment's
    # the contract topics (the launcher waits for the recorder on them) and the commands; not the 1 kHz raw streams
    recorded = json.dumps([t.name for t in topics.ALL_TOPICS] + ["/arm_controller/joint_trajectory"])
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "sm_learner.experiment.launch", "--robot", str(cfg), "--run-dir", str(run_dir),
                          "--nodes", "recorder,fake_arm,robot,explorer", "--transitions", str(transitions),
                          "--status-period", "10", "-p", "fake_arm.move_time=0.001",
                          "-p", f"fake_arm.joint_state_rate={RATE}", "-p", f"fake_arm.scan_rate={RATE}",
                          "-p", "fake_arm.scene=MM", "-p", f"recorder.topics={recorded}"],
                         cwd=REPO, env=env, capture_output=True, text=True, timeout=1200)
    wall = time.monotonic() - t0
    if out.returncode != 0:
        raise SystemExit(out.stdout[-2000:] + out.stderr[-2000:])
    summary = json.loads((run_dir / "summary.json").read_text())
    cmd_times, rows = [], []
    for m in BagReader(run_dir).messages(topics=[topics.TRANSITIONS.absolute, "/arm_controller/joint_trajectory"]):
        if m.topic == topics.TRANSITIONS.absolute:
            rows.append(codecs.decode_transitions(m.message, 3, 10))
        else:
            cmd_times.append(m.log_time_ns)
    world = make_world("arm", int(summary["config"]["seed"]))
    mispaired = 0
    for r in rows:
        for m, s in ((r.m_t, r.s_t), (r.m_t1, r.s_t1)):
            expect, valid = world.sense(m.astype(np.float64), np.zeros(2))
            bad = ~valid | (np.abs(expect - s).max(axis=1) > 1e-3)
            mispaired += int(bad.sum())
    span = (cmd_times[-1] - cmd_times[0]) * 1e-9
    n_tr = sum(len(r) for r in rows)
    return {"commands": len(cmd_times), "span_s": span, "commands_per_s": (len(cmd_times) - 1) / span,
            "transitions": n_tr, "transitions_per_s": n_tr / span, "mispaired_halves": mispaired,
            "discarded": summary["transitions"]["discarded"], "by_reason": summary["robot"]["discarded_by_reason"],
            "wall_s": wall}


def core_benchmark(js_rate: float, seconds: float = 20.0, camera: bool = False) -> dict:
    """Feed the pure Pairer a synthetic session (3 joints, commands every 0.25 s, smooth moves of
    0.15 s, position-only joint states with noise) and time it: CPU seconds per second of session."""
    from sm_sim.robot import Pairer, RawImage, robot_config_from_dict
    h, w = 480, 640
    cfg = robot_config_from_dict({
        "joints": {"names": ["j1", "j2", "j3"], "low": [-1.0] * 3, "high": [1.0] * 3, "max_velocity": 100.0},
        "command": {"topic": "/c", "time_from_start": 0.15},
        "sensation": {"topic": "/s", "type": "Image" if camera else "LaserScan", "size": h * w * 3 if camera else 10},
        "settle": {"settle_time": 0.05, "timeout": 1.0, "sensation_timeout": 0.5}})
    p = Pairer(cfg)
    rng = np.random.default_rng(0)
    names = ["j3", "gripper", "j1", "j2"]
    frame = np.zeros(h * w * 3, np.uint8)
    s_rate = 30.0 if camera else 200.0
    events = []
    dt_js, dt_s = int(1e9 / js_rate), int(1e9 / s_rate)
    end = int(seconds * 1e9)
    events += [(t, 0) for t in range(dt_js, end, dt_js)] + [(t, 1) for t in range(dt_s, end, dt_s)]
    events += [(t, 2) for t in range(0, end, 250_000_000)]
    events.sort()
    start = target = np.zeros(3)
    t_cmd = 0
    peak = 0
    cpu0 = time.process_time()
    for t, kind in events:
        a = min(1.0, (t - t_cmd) / 150e6)
        pos = start + a ** 3 * (10 - 15 * a + 6 * a * a) * (target - start)
        if kind == 2:
            start, target, t_cmd = pos, rng.uniform(-1, 1, 3), t
            p.command(target, t)
        elif kind == 0:
            q = pos + rng.normal(0, 2e-4, 3)
            p.joint_state(names, [q[2], 0.0, q[0], q[1]], [np.nan] * 4, t, t + 200_000)
        else:
            v = RawImage(h, w, "rgb8", w * 3, frame) if camera else np.full(10, 1.0, np.float32)
            p.sensation(v, t, t + 1_000_000)
        peak = max(peak, p.buffered_bytes)
    cpu = time.process_time() - cpu0
    return {"js_rate": js_rate, "camera": camera, "cpu_share": cpu / seconds,
            "messages_per_s": len(events) / cpu, "samples_ok": p.samples_ok, "commands": p.commands,
            "peak_buffer_mb": peak / 2**20}


CAMERA_CONFIG = """
name: camera_arm
joints: {names: [j1, j2], low: [-1.0, -1.0], high: [1.0, 1.0], max_velocity: 10.0}
command: {topic: /arm/joint_trajectory, type: trajectory, time_from_start: 0.2}
joint_states: {topic: /arm/joint_states}
sensation: {topic: /arm/image, type: Image, size: 921600}
settle: {position_tolerance: 0.01, velocity_threshold: 0.05, settle_time: 0.05, timeout: 2.0, sensation_timeout: 0.5}
transitions_per_message: 4
"""


def camera_benchmark(seconds: float, tmp: Path) -> dict:
    """The live bridge's memory and CPU with a 640x480 RGB camera at 30 Hz and 500 Hz joint states."""
    from sm_msgs_py import ros_env, topics
    domain = ros_env.claim_domain_id()
    env = ros_env.child_env(domain)
    ros_env.configure(os.environ, domain)
    import rclpy
    from sensor_msgs.msg import Image, JointState
    from trajectory_msgs.msg import JointTrajectory

    from sm_sim.ros import robot_io
    cfg = tmp / "camera.yaml"
    cfg.write_text(CAMERA_CONFIG)
    bridge = subprocess.Popen([sys.executable, "-m", "sm_sim.nodes.robot", "--ros-args", "-p", f"config:={cfg}",
                               "-p", "fail_after:=0"], env=env, stdout=open(tmp / "bridge.log", "wb"),
                              stderr=subprocess.STDOUT, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node("bench_camera")
    cmd = node.create_publisher(JointTrajectory, "/arm/joint_trajectory", topics.COMMAND_QOS)
    js = node.create_publisher(JointState, "/arm/joint_states", topics.COMMAND_QOS)
    cam = node.create_publisher(Image, "/arm/image", topics.SENSOR_QOS)
    img = Image(height=480, width=640, encoding="rgb8", step=640 * 3)
    img.data = bytes(640 * 480 * 3)
    rss: list[tuple[float, float]] = []

    def status(key: str) -> float:
        for line in open(f"/proc/{bridge.pid}/status"):
            if line.startswith(key):
                return float(line.split()[1]) / 1024
        return float("nan")
    try:
        deadline = time.monotonic() + 60
        while (cmd.get_subscription_count() == 0 or js.get_subscription_count() == 0
               or cam.get_subscription_count() == 0) and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        time.sleep(1.0)
        cpu0 = sum(float(x) for x in open(f"/proc/{bridge.pid}/stat").read().split()[13:15]) / os.sysconf("SC_CLK_TCK")
        t0 = time.monotonic()
        next_js = next_cam = next_cmd = t0
        rng = np.random.default_rng(0)
        target = np.zeros(2)
        commands = 0
        while time.monotonic() - t0 < seconds:
            now = time.monotonic()
            if now >= next_cmd:
                target = rng.uniform(-0.9, 0.9, 2)
                cmd.publish(robot_io.encode_command(target, ["j1", "j2"], "trajectory", 0.2))
                commands += 1
                next_cmd += 1.0
            if now >= next_js:       # the arm jumps to the target: settles at once
                js.publish(robot_io.encode_joint_state(["j1", "j2"], target, [0.0, 0.0], time.time_ns()))
                next_js += 1 / 500
            if now >= next_cam:
                img.header.stamp = robot_io.stamp_from_ns(time.time_ns())
                cam.publish(img)
                next_cam += 1 / 30
                rss.append((now - t0, status("VmRSS")))
            time.sleep(max(0.0, min(next_js, next_cam, next_cmd) - time.monotonic()))
        wall = time.monotonic() - t0
        cpu = sum(float(x) for x in open(f"/proc/{bridge.pid}/stat").read().split()[13:15]) / os.sysconf("SC_CLK_TCK")
        peak = status("VmHWM")
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        import signal
        bridge.send_signal(signal.SIGINT)   # our own process, by its PID
        try:
            bridge.wait(timeout=15)
        except subprocess.TimeoutExpired:
            bridge.kill()
            bridge.wait()
    log = (tmp / "bridge.log").read_text()
    ok = [line for line in log.splitlines() if "final counters" in line]
    return {"rss_first_mb": rss[0][1], "rss_last_mb": rss[-1][1], "rss_max_mb": max(r for _, r in rss),
            "hwm_mb": peak, "cpu_share": (cpu - cpu0) / wall, "commands": commands, "final": ok[-1] if ok else ""}


OFFLINE_CONFIG = {
    "name": "session", "joints": {"names": ["j1", "j2", "j3"], "low": [-1.0] * 3, "high": [1.0] * 3,
                                  "max_velocity": 100.0},
    "command": {"topic": "/arm_controller/joint_trajectory", "type": "trajectory", "time_from_start": 0.15},
    "sensation": {"topic": "/scan", "type": "LaserScan", "size": 10},
    "settle": {"position_tolerance": 0.01, "velocity_threshold": 0.05, "settle_time": 0.05, "timeout": 1.0,
               "sensation_timeout": 0.5},
    "ground_truth": {"topic": "/tip_position", "held_out": 100}}


def write_offline_session(path: Path, commands: int, camera: bool) -> dict:
    """A robot session as a rosbag2 MCAP folder written by rosbags (not our recorder): a command
    every 0.25 s, smooth 0.15 s moves, position-only joint states at 500 Hz with an extra joint
    and encoder noise, scans (or 640x480 RGB images at 30 Hz) and tip positions at 200 Hz, the
    sensor stamped by its own clock 2 ms late."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    hdr = lambda ns, frame="": Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)  # noqa: E731
    names = ["j1", "j2", "j3"]
    rng = np.random.default_rng(0)
    s_rate = 30.0 if camera else 200.0
    end = commands * 250_000_000
    events = [(t, 0) for t in range(2_000_000, end, 2_000_000)]
    events += [(t, 1) for t in range(int(1e9 / s_rate), end, int(1e9 / s_rate))]
    events += [(t, 2) for t in range(0, end, 250_000_000)]
    events.sort()
    frame = np.zeros(480 * 640 * 3, np.uint8)
    start = target = np.zeros(3)
    t_cmd, counts, nbytes = 0, {}, 0
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {
            "cmd": w.add_connection(OFFLINE_CONFIG["command"]["topic"], "trajectory_msgs/msg/JointTrajectory", typestore=ts),
            "js": w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts),
            "s": w.add_connection("/image" if camera else "/scan",
                                  "sensor_msgs/msg/Image" if camera else "sensor_msgs/msg/LaserScan", typestore=ts),
            "tip": w.add_connection("/tip_position", "geometry_msgs/msg/PointStamped", typestore=ts)}

        def write(key: str, ns: int, msg, type_name: str) -> None:
            nonlocal nbytes
            raw = ts.serialize_cdr(msg, type_name)
            nbytes += len(raw)
            counts[key] = counts.get(key, 0) + 1
            w.write(conns[key], ns, raw)
        for t, kind in events:
            a = min(1.0, (t - t_cmd) / 150e6)
            pos = start + a ** 3 * (10 - 15 * a + 6 * a * a) * (target - start)
            if kind == 2:
                start, target, t_cmd = pos, rng.uniform(-0.9, 0.9, 3), t
                write("cmd", t, T["trajectory_msgs/msg/JointTrajectory"](header=hdr(0), joint_names=names, points=[
                    T["trajectory_msgs/msg/JointTrajectoryPoint"](
                        positions=target.copy(), velocities=np.zeros(3), accelerations=np.zeros(3), effort=np.zeros(0),
                        time_from_start=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=150_000_000))]),
                      "trajectory_msgs/msg/JointTrajectory")
            elif kind == 0:
                q = pos + rng.normal(0, 2e-4, 3)
                write("js", t + 300_000, T["sensor_msgs/msg/JointState"](
                    header=hdr(t), name=["j3", "gripper", "j1", "j2"], position=np.array([q[2], 0.0, q[0], q[1]]),
                    velocity=np.full(4, np.nan), effort=np.zeros(0)), "sensor_msgs/msg/JointState")
            else:
                if camera:
                    msg = T["sensor_msgs/msg/Image"](header=hdr(t - 2_000_000, "camera"), height=480, width=640,
                                                     encoding="rgb8", is_bigendian=0, step=640 * 3, data=frame)
                    write("s", t + 1_000_000, msg, "sensor_msgs/msg/Image")
                else:
                    msg = T["sensor_msgs/msg/LaserScan"](
                        header=hdr(t - 2_000_000, "laser"), angle_min=0.0, angle_max=5.65, angle_increment=0.628,
                        time_increment=0.0, scan_time=0.005, range_min=0.0, range_max=20.0,
                        ranges=(1.0 + pos.sum() + np.arange(10)).astype(np.float32), intensities=np.zeros(0, np.float32))
                    write("s", t + 1_000_000, msg, "sensor_msgs/msg/LaserScan")
                write("tip", t + 400_000, T["geometry_msgs/msg/PointStamped"](
                    header=hdr(t, "base"), point=T["geometry_msgs/msg/Point"](x=float(pos[0]), y=float(pos[1]), z=0.0)),
                    "geometry_msgs/msg/PointStamped")
    return {"messages": sum(counts.values()), "by_topic": counts, "payload_mb": nbytes / 2**20}


_ROSBAGS_READ = """
import json, resource, sys, time
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
ts = get_typestore(Stores.ROS2_JAZZY)
c0 = time.process_time(); n = 0
with Reader(sys.argv[1]) as r:
    for conn, _, raw in r.messages():
        ts.deserialize_cdr(raw, conn.msgtype); n += 1
print(json.dumps({"cpu_s": time.process_time() - c0, "messages": n,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""
_OUR_PAIRING = """
import json, resource, sys, time
from sm_sim.ros.robot_bag import pair_robot_bags
from sm_sim.robot import robot_config_from_dict
cfg = robot_config_from_dict(json.loads(sys.argv[2]))
c0 = time.process_time()
out = pair_robot_bags([sys.argv[1]], cfg)
print(json.dumps({"cpu_s": time.process_time() - c0, "transitions": len(out.m_t),
                  "messages": sum(sum(r["messages"].values()) for r in out.bags), "skipped": len(out.skipped),
                  "failed": {k: v for k, v in out.counters.items() if k.startswith("failed") and v},
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def offline_benchmark(commands: int, tmp: Path, camera: bool = False) -> dict:
    """Offline pairing of an independently written session bag against rosbags' deserialize alone."""
    bag = tmp / "session"
    made = write_offline_session(bag, commands, camera)
    cfg = json.loads(json.dumps(OFFLINE_CONFIG))
    if camera:
        cfg["sensation"] = {"topic": "/image", "type": "Image", "size": 480 * 640 * 3}
    env = {**os.environ, "PYTHONPATH": str(REPO)}

    def child(code: str, *args: str) -> dict:
        out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, cwd=REPO,
                             timeout=3600)
        if out.returncode != 0:
            raise SystemExit(out.stderr[-3000:])
        return json.loads(out.stdout.strip().splitlines()[-1])
    base = child(_ROSBAGS_READ, str(bag))
    ours = child(_OUR_PAIRING, str(bag), json.dumps(cfg))
    size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
    return {**made, "bag_mb": size / 2**20, "rosbags": base, "ours": ours, "ratio": ours["cpu_s"] / base["cpu_s"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--transitions", type=int, default=150)
    ap.add_argument("--flood-seconds", type=float, default=3.0)
    ap.add_argument("--quick", action="store_true", help="50 transitions, 2 s of flooding (for the tests)")
    ap.add_argument("--core", action="store_true", help="the pure pairing core alone (no ROS)")
    ap.add_argument("--camera", type=float, default=0.0, metavar="SECONDS",
                    help="a live bridge with a 640x480 RGB camera at 30 Hz for SECONDS: its memory and CPU")
    ap.add_argument("--offline", type=int, default=0, metavar="COMMANDS",
                    help="offline pairing of a COMMANDS-command session bag against rosbags' deserialize")
    ap.add_argument("--offline-camera", type=int, default=0, metavar="COMMANDS",
                    help="the same with a 640x480 RGB camera at 30 Hz (about 7 MB per command)")
    args = ap.parse_args(argv)
    if args.offline or args.offline_camera:
        camera = bool(args.offline_camera)
        with tempfile.TemporaryDirectory(prefix="bench_robot_") as d:
            r = offline_benchmark(args.offline_camera or args.offline, Path(d), camera)
        print(f"machine: {os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f}")
        b, o = r["rosbags"], r["ours"]
        print(f"bag: {r['messages']} messages {r['by_topic']}, {r['bag_mb']:.0f} MB")
        print("| offline | CPU s | messages/s of CPU | peak memory MB | transitions |")
        print("|---|---|---|---|---|")
        print(f"| baseline: rosbags reads and deserializes every message | {b['cpu_s']:.2f} | "
              f"{b['messages'] / b['cpu_s']:.0f} | {b['peak_mb']:.0f} | - |")
        print(f"| sm-replay --robot's pairing, streamed | {o['cpu_s']:.2f} | {o['messages'] / o['cpu_s']:.0f} | "
              f"{o['peak_mb']:.0f} | {o['transitions']} (skipped {o['skipped']}, {o['failed']}) |")
        print(f"ratio (ours / rosbags): {r['ratio']:.2f}")
        return 0
    if args.camera:
        with tempfile.TemporaryDirectory(prefix="bench_robot_") as d:
            r = camera_benchmark(args.camera, Path(d))
        print(f"machine: {os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f}")
        print("| bridge, 640x480 RGB 30 Hz + joint states 500 Hz | RSS first / last / max MB | peak (VmHWM) MB "
              "| CPU share |")
        print("|---|---|---|---|")
        print(f"| {args.camera:.0f} s, {r['commands']} commands | {r['rss_first_mb']:.0f} / {r['rss_last_mb']:.0f} / "
              f"{r['rss_max_mb']:.0f} | {r['hwm_mb']:.0f} | {r['cpu_share']:.2f} |")
        print(r["final"])
        return 0
    if args.core:
        print(f"machine: {os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f}")
        print("| pairing core | joint states/s | CPU share (1 = one core) | messages/s of CPU | samples ok / commands "
              "| peak buffered MB |")
        print("|---|---|---|---|---|---|")
        for rate, camera in ((500.0, False), (1000.0, False), (500.0, True)):
            r = core_benchmark(rate, camera=camera)
            print(f"| {'640x480 RGB camera 30 Hz' if camera else 'scan 200 Hz'} | {rate:.0f} | {r['cpu_share']:.3f} "
                  f"| {r['messages_per_s']:.0f} | {r['samples_ok']} / {r['commands']} | {r['peak_buffer_mb']:.1f} |")
        return 0
    if args.quick:
        args.transitions, args.flood_seconds = 50, 2.0
    with tempfile.TemporaryDirectory(prefix="bench_robot_") as d:
        tmp = Path(d)
        b = bridge_run(args.transitions, tmp)
        taken, sent = fake_arm_command_rate(args.flood_seconds, tmp)
    print(f"machine: {os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f}")
    print("| measurement | commands/s | transitions/s | mis-paired |")
    print("|---|---|---|---|")
    print(f"| baseline: fake arm flooded, commands it took in ({sent:.0f}/s sent) | {taken:.0f} | - | - |")
    print(f"| bridge, one command in flight ({b['commands']} commands, {b['transitions']} transitions, "
          f"{b['discarded']} discarded {b['by_reason']}) | {b['commands_per_s']:.1f} | {b['transitions_per_s']:.1f} "
          f"| {b['mispaired_halves']} |")
    return 0 if b["mispaired_halves"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
