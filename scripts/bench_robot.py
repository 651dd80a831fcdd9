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

``python scripts/bench_robot.py [--transitions N] [--quick]``; prints one table.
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

    from sm_sim.nodes import robot_io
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
    env.pop("ROS_DOMAIN_ID", None)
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--transitions", type=int, default=150)
    ap.add_argument("--flood-seconds", type=float, default=3.0)
    ap.add_argument("--quick", action="store_true", help="50 transitions, 2 s of flooding (for the tests)")
    args = ap.parse_args(argv)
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
