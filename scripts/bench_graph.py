#!/usr/bin/env python3
"""End-to-end throughput of the graph: explorer -> simulator -> learner, none lost.

Starts the real nodes as processes in a private ROS domain and measures:
  1. transitions/s from the first to the last transition batch seen on /sm/transitions, with
     commands sent (explorer), transitions published (simulator) and received (learner)
     counted, for the batched command path and, as the baseline in the same run, one
     JointState per command;
  2. the learner's training steps/s while it is receiving, beside the same Trainer offline
     in this process on the same amount of data (one torch thread each).
Prints figures and the machine; asserts nothing about speed.
"""
from __future__ import annotations

import argparse
import os
import platform
import signal
import subprocess
import sys
import time

from sm_msgs_py import ros_env

DOMAIN = ros_env.claim_domain_id()
ros_env.configure(os.environ, DOMAIN)

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from std_msgs.msg import Float32MultiArray  # noqa: E402

from sm_msgs_py import codecs, topics  # noqa: E402


def start(module: str, log, **params) -> subprocess.Popen:
    args = [sys.executable, "-m", module, "--ros-args"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    return subprocess.Popen(args, env=ros_env.child_env(DOMAIN), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def reap(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def run_case(world: str, transitions: int, per_message: int, log_path: str) -> dict:
    node = rclpy.create_node(f"bench_graph_{per_message}")
    seen = {"rows": 0, "first": None, "last": None}
    diag: dict[str, dict] = {}
    status: dict[str, float] = {}

    def on_transitions(msg):
        now = time.perf_counter()
        seen["rows"] += len(codecs.decode_transitions(msg))
        seen["first"] = seen["first"] or now
        seen["last"] = now

    def on_diag(msg):
        for s in msg.status:
            diag[s.name] = {kv.key: float(kv.value) for kv in s.values}

    node.create_subscription(Float32MultiArray, topics.TRANSITIONS.name, on_transitions, topics.STREAM_QOS)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, on_diag, topics.DIAGNOSTICS.qos)
    node.create_subscription(DiagnosticArray, topics.LEARNER_STATUS.name,
                             lambda m: status.update(codecs.decode_metrics(m)), topics.STATUS_QOS)
    log = open(log_path, "ab")
    procs = [start("sm_sim.nodes.simulator", log, world=world, exploration="MMT", seed=0),
             start("sm_learner.nodes.learner", log, steps=10**9, warmup=1000, eval_every=200)]
    try:
        deadline = time.monotonic() + 120
        while not (node.count_subscribers(topics.TRANSITIONS.name) >= 2
                   and node.count_subscribers(topics.MOTOR_COMMAND_BATCH.name) >= 1
                   and node.count_subscribers(topics.MOTOR_COMMAND.name) >= 1) and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        procs.append(start("sm_sim.nodes.explorer", log, seed=1, transitions=transitions,
                           commands_per_message=per_message, window=20 if per_message > 1 else 400))
        deadline = time.monotonic() + 600
        while seen["rows"] < transitions and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        # the explorer exits once the simulator reports the target; then let the 1 Hz diagnostics catch up
        t_end = time.monotonic() + 30
        while procs[-1].poll() is None and time.monotonic() < t_end:
            rclpy.spin_once(node, timeout_sec=0.05)
        t_end = time.monotonic() + 15  # the nodes' counters come at 1 Hz: wait for the final ones
        while time.monotonic() < t_end and not (
                "sm_explorer" in diag and diag.get("sm_learner", {}).get("received", -1) >= seen["rows"]
                and diag.get("sm_simulator", {}).get("published", -1) >= seen["rows"]):
            rclpy.spin_once(node, timeout_sec=0.05)
        steps_per_s = status.get("steps_per_s", float("nan"))
    finally:
        reap(procs)
        node.destroy_node()
        log.close()
    elapsed = (seen["last"] - seen["first"]) if seen["first"] else float("nan")
    sim, learner, explorer = diag.get("sm_simulator", {}), diag.get("sm_learner", {}), diag.get("sm_explorer", {})
    return {"per_message": per_message, "transitions": seen["rows"], "seconds": elapsed,
            "rate": seen["rows"] / elapsed if elapsed else float("nan"),
            "sent_commands": int(explorer.get("sent_commands", -1)), "published": int(sim.get("published", -1)),
            "received_by_learner": int(learner.get("received", -1)), "rejected": int(sim.get("rejected", 0)),
            "learner_steps_per_s_while_receiving": steps_per_s}


def offline_steps_per_s(world: str, n: int, steps: int) -> float:
    import torch

    from sm_learner.data import TransitionData
    from sm_learner.trainer import TrainConfig, Trainer
    from sm_sim import Exploration, make_world

    torch.set_num_threads(1)
    batch = Exploration(make_world(world, 0), "MMT", 0).collect(n)
    data = TransitionData.from_batch(batch)
    tr = Trainer(TrainConfig(max_steps=10**9, lr_decay_steps=10**6), data.motor_dim, data.sensation_dim)
    tr.fit_normalization(data)
    tr.train(data, n_steps=20, progress=False)
    t0 = time.perf_counter()
    tr.train(data, n_steps=steps, progress=False)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", default="discrete", choices=("discrete", "arm", "arm_rgb"))
    ap.add_argument("--transitions", type=int, default=60000)
    ap.add_argument("--baseline-transitions", type=int, default=6000, help="for the one-JointState-per-command case")
    ap.add_argument("--log", default="/tmp/bench_graph.log")
    ap.add_argument("--quick", action="store_true", help="tiny sizes, for the test suite")
    args = ap.parse_args()
    if args.quick:
        args.transitions, args.baseline_transitions = 3000, 400
    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}; "
          f"world {args.world}; ROS domain {DOMAIN}")
    rclpy.init()
    try:
        batched = run_case(args.world, args.transitions, 100, args.log)
        single = run_case(args.world, args.baseline_transitions, 1, args.log)
    finally:
        rclpy.try_shutdown()
    offline = offline_steps_per_s(args.world, 20000 if not args.quick else 3000, 1000 if not args.quick else 50)
    for name, r in (("batched (100 commands/message)", batched), ("baseline (1 JointState/command)", single)):
        lost = r["published"] - r["received_by_learner"]
        print(f"{name:34s} {r['rate']:10.0f} transitions/s  ({r['transitions']} in {r['seconds']:.2f} s; "
              f"sent {r['sent_commands']} commands, simulator published {r['published']}, "
              f"learner received {r['received_by_learner']}, lost {lost}, rejected {r['rejected']})")
    print(f"ratio batched / baseline: {batched['rate'] / single['rate']:.1f}x")
    w = batched["learner_steps_per_s_while_receiving"]
    print(f"learner steps/s while receiving: {w:.0f}; offline (same Trainer, this process): {offline:.0f}; "
          f"ratio {w / offline:.2f}")


if __name__ == "__main__":
    main()
