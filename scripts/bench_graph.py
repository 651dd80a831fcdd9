#!/usr/bin/env python3
"""End-to-end throughput of the graph: explorer -> simulator -> learner, none lost.

Starts the real nodes as processes in a private ROS domain and measures:
  1. transitions/s from the first to the last transition batch seen on /sm/transitions, with
     commands sent (explorer), transitions published (simulator) and received (learner)
     counted, for the batched command path and, as the baseline in the same run, one
     JointState per command;
  2. the learner's training steps/s while it is receiving, beside the same Trainer offline
     in this process on the same amount of data (one torch thread each).
  3. ``--soak``: the whole graph (recorder, simulator, learner, evaluator, explorer) for
     ``--soak-transitions`` (default 2,000,000) transitions, sampling every node's resident
     memory (/proc/PID/status VmRSS) and the throughput every ``--sample-period`` s; reports
     each node's RSS growth after the warm-up (the first 20 % of the transitions; the learner's
     replay buffer is sized to fill during it), messages lost (simulator published vs learner
     received vs bag, and sequence gaps) and throughput over time (first vs last fifth).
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


def rss_kib(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def soak(world: str, transitions: int, period: float, log_path: str, bag_path: str) -> dict:
    """Run the graph for ``transitions`` transitions; sample RSS and throughput; count losses."""
    from sm_msgs_py.bag import BagReader
    from sm_msgs_py.reliability import per_topic

    node = rclpy.create_node("bench_graph_soak")
    diag: dict[str, dict] = {}

    def on_diag(msg):
        for st in msg.status:
            diag[st.name] = {kv.key: float(kv.value) for kv in st.values}

    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, on_diag, topics.DIAGNOSTICS.qos)
    log = open(log_path, "ab")
    procs = {
        "recorder": start("sm_msgs_py.nodes.recorder", log, output=bag_path),
        "simulator": start("sm_sim.nodes.simulator", log, world=world, exploration="MMT", seed=0),
        "learner": start("sm_learner.nodes.learner", log, steps=10**9, warmup=1000, eval_every=500,
                         buffer_capacity=min(100_000, max(2000, transitions // 10))),
        "evaluator": start("sm_learner.nodes.evaluator", log, log_every=20),
    }
    samples = []
    try:
        deadline = time.monotonic() + 180
        ready = lambda: (diag.get("sm_simulator", {}).get("matched.sm.transitions", 0) >= 2  # noqa: E731
                         and diag.get("sm_simulator", {}).get("matched.sm.sensation", 0) >= 1
                         and diag.get("sm_learner", {}).get("matched.sm.encoding", 0) >= 2)
        while not ready() and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        procs["explorer"] = start("sm_sim.nodes.explorer", log, seed=1, transitions=transitions, subscribers=2)
        t0 = time.monotonic()
        next_sample = t0
        while time.monotonic() - t0 < 6 * 3600:
            rclpy.spin_once(node, timeout_sec=0.1)
            now = time.monotonic()
            if now >= next_sample:
                valid = int(diag.get("sm_simulator", {}).get("valid", 0))
                samples.append({"t": now - t0, "valid": valid, **{n: rss_kib(p.pid) for n, p in procs.items()}})
                s = samples[-1]
                print(f"  {s['t']:7.0f} s  {valid:>9d} transitions  RSS MiB: " + "  ".join(
                    f"{n} {s[n] / 1024:.0f}" for n in procs), flush=True)
                next_sample = now + period
            if procs["explorer"].poll() is not None:
                break
        end = time.monotonic() + 5
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        reap(list(procs.values()))
        end = time.monotonic() + 3
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        node.destroy_node()
        log.close()
    sim, learner = diag.get("sm_simulator", {}), diag.get("sm_learner", {})
    try:
        reader = BagReader(bag_path)
        in_bag = reader.summary()["message_counts"].get(topics.TRANSITIONS.absolute, -1)
    except Exception:  # noqa: BLE001
        in_bag = -1
    warm = next((s for s in samples if s["valid"] >= 0.2 * transitions), samples[0] if samples else None)
    last = samples[-1] if samples else None
    growth = {n: (last[n] - warm[n]) / warm[n] if warm and warm[n] else float("nan") for n in procs}
    fifth = max(1, len(samples) // 5)

    def rate(part):
        if len(part) < 2:
            return float("nan")
        return (part[-1]["valid"] - part[0]["valid"]) / max(part[-1]["t"] - part[0]["t"], 1e-9)
    return {"samples": samples, "growth": growth, "warm_rss": {n: warm[n] for n in procs} if warm else {},
            "last_rss": {n: last[n] for n in procs} if last else {},
            "collected": int(sim.get("valid", -1)), "published": int(sim.get("published", -1)),
            "received_by_learner": int(learner.get("received", -1)),
            "transitions_messages_published": int(sim.get("published.sm.transitions", -1)),
            "transitions_messages_in_bag": in_bag,
            "learner_gaps": sum(per_topic(learner, "gaps").values()),
            "rate_first_fifth": rate(samples[:fifth + 1]), "rate_last_fifth": rate(samples[-fifth - 1:]),
            "rate_overall": rate(samples), "seconds": last["t"] if last else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", default="discrete", choices=("discrete", "arm", "arm_rgb"))
    ap.add_argument("--transitions", type=int, default=60000)
    ap.add_argument("--baseline-transitions", type=int, default=6000, help="for the one-JointState-per-command case")
    ap.add_argument("--log", default="/tmp/bench_graph.log")
    ap.add_argument("--quick", action="store_true", help="tiny sizes, for the test suite")
    ap.add_argument("--soak", action="store_true", help="long run of the whole graph: RSS, losses, throughput")
    ap.add_argument("--soak-transitions", type=int, default=2_000_000)
    ap.add_argument("--sample-period", type=float, default=10.0, help="seconds between two RSS samples (soak)")
    ap.add_argument("--soak-bag", default="/tmp/bench_graph_soak.mcap")
    args = ap.parse_args()
    if args.quick:
        args.transitions, args.baseline_transitions = 3000, 400
        args.soak_transitions, args.sample_period = min(args.soak_transitions, 20000), 1.0
    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}; "
          f"world {args.world}; ROS domain {DOMAIN}")
    if args.soak:
        rclpy.init()
        try:
            r = soak(args.world, args.soak_transitions, args.sample_period, args.log, args.soak_bag)
        finally:
            rclpy.try_shutdown()
        lost = r["published"] - r["received_by_learner"]
        print(f"soak: {r['collected']} transitions in {r['seconds']:.0f} s ({r['rate_overall']:.0f}/s overall); "
              f"throughput first fifth {r['rate_first_fifth']:.0f}/s, last fifth {r['rate_last_fifth']:.0f}/s")
        print(f"soak: simulator published {r['published']}, learner received {r['received_by_learner']} "
              f"(lost {lost}, sequence gaps {r['learner_gaps']}); /sm/transitions messages published "
              f"{r['transitions_messages_published']}, in the bag {r['transitions_messages_in_bag']}")
        for n in r["growth"]:
            print(f"soak: RSS {n:9s} after warm-up {r['warm_rss'].get(n, 0) / 1024:7.1f} MiB -> end "
                  f"{r['last_rss'].get(n, 0) / 1024:7.1f} MiB  growth {100 * r['growth'][n]:+.1f} %")
        return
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
