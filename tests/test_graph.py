"""The real ROS 2 graph, started as OS processes: robustness, launcher behaviour, bags.

Every process is started by this test run (in its private ROS domain) and reaped by PID.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float32MultiArray

from sm_msgs_py import ContractError, codecs, topics
from sm_msgs_py.bag import BagReader, bag_summary
import proc_util
from proc_util import reap, start, wait_for

pytestmark = pytest.mark.integration


@pytest.fixture
def ros_node():
    rclpy.init()
    node = rclpy.create_node("test_observer")
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


def spin_until(node, predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if predicate():
            return True
    return bool(predicate())


def spin_until_all(node, conditions: dict, timeout: float) -> list[str]:
    """Spin until every named condition holds; returns the names of those that never did."""
    unmet = lambda: [name for name, ok in conditions.items() if not ok()]  # noqa: E731
    spin_until(node, lambda: not unmet(), timeout)
    return unmet()


def node_cmd(module: str, **params) -> list[str]:
    args = ["-m", module, "--ros-args"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    return args


def test_nodes_reject_garbage_and_keep_serving(tmp_path, ros_node):
    diags: dict[str, dict] = {}
    rows = []
    learner_status = {}

    def on_diag(msg):
        for s in msg.status:
            diags[s.name] = {kv.key: float(kv.value) for kv in s.values}

    ros_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, on_diag, topics.DIAGNOSTICS.qos)
    def on_transitions(msg):
        try:
            rows.append(len(codecs.decode_transitions(msg, 3, 4)))
        except ContractError:
            pass  # the garbage publisher's; the nodes must reject it too

    ros_node.create_subscription(Float32MultiArray, topics.TRANSITIONS.name, on_transitions, topics.STREAM_QOS)
    ros_node.create_subscription(DiagnosticArray, topics.LEARNER_STATUS.name,
                                 lambda m: learner_status.update(codecs.decode_metrics(m)), topics.STATUS_QOS)
    procs = [
        start(node_cmd("sm_sim.nodes.simulator", world="discrete", exploration="MM", seed=3), tmp_path / "sim.log"),
        start(node_cmd("sm_learner.nodes.learner", warmup=50, steps=100000, eval_every=50), tmp_path / "learner.log"),
        start(node_cmd("sm_learner.nodes.evaluator"), tmp_path / "evaluator.log"),
    ]
    try:
        unmet = spin_until_all(ros_node, {
            "2 transitions readers": lambda: ros_node.count_subscribers(topics.TRANSITIONS.name) >= 2,
            "an encoding reader": lambda: ros_node.count_subscribers(topics.ENCODING.name) >= 1,
            "a transitions writer": lambda: ros_node.count_publishers(topics.TRANSITIONS.name) >= 1,
            "sm_learner on the graph": lambda: "sm_learner" in ros_node.get_node_names()}, 180)
        assert not unmet, f"the graph did not come up: never seen {unmet}"
        # The naive agent subscribes to no ground truth.
        subs = dict(ros_node.get_subscriber_names_and_types_by_node("sm_learner", "/"))
        assert topics.TRANSITIONS.absolute in subs and topics.PROBE_MOTOR.absolute in subs
        assert not set(subs) & topics.GROUND_TRUTH_TOPICS, subs
        assert not set(subs) & {topics.PROBE_POSITION.absolute, topics.TRANSLATION.absolute, topics.METRICS.absolute}

        # every node that is to see the garbage must be matched first (the test's reader is one more)
        readers = {topics.TRANSITIONS.name: 2, topics.LEARNER_STATUS.name: 2}
        pub = start(["tests/procs/garbage_pub.py", "300", json.dumps(readers)], tmp_path / "garbage.log")
        procs.append(pub)
        unmet = spin_until_all(ros_node, {
            "300 transition rows": lambda: sum(rows) >= 300,
            "simulator rejected 10": lambda: diags.get("sm_simulator", {}).get("rejected", 0) >= 10,
            "learner rejected 4": lambda: diags.get("sm_learner", {}).get("rejected", 0) >= 4,
            "evaluator rejected 2": lambda: diags.get("sm_evaluator", {}).get("rejected", 0) >= 2,
            "learner trained": lambda: learner_status.get("step", 0) > 0}, 180)
        logs = "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in tmp_path.glob("*.log"))
        assert not unmet, (f"never seen: {unmet}", sum(rows), diags, learner_status, logs)
        # Exactly the malformed ones were rejected; the good pairs all became transitions.
        assert diags["sm_simulator"]["rejected"] == 10
        assert diags["sm_learner"]["rejected"] == 4
        assert sum(rows) == 300
        assert all(p.poll() is None for p in procs[:3]), logs
        sim_log = (tmp_path / "sim.log").read_text()
        assert "rejected a message on /sm/motor_command" in sim_log
        assert re.search(r"position\[m2\]=99\.0|name=\['a', 'b', 'c'\]", sim_log)
    finally:
        reap(procs)


# ---------------------------------------------------------------------- launcher
def launch(run_dir: Path, *args: str, log: Path) -> subprocess.Popen:
    return proc_util.launch(run_dir, "--status-period", "1", *args, log=log)


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def wait_training(log: Path, timeout: float) -> bool:
    return wait_for(lambda: re.search(r"step [1-9]\d*/", log.read_text(errors="replace")) is not None, timeout, 0.5)


@pytest.mark.parametrize("signame", ["SIGINT"])
def test_ctrl_c_leaves_indexed_bag_and_summary(tmp_path, signame):
    run_dir, log = tmp_path / "run", tmp_path / "launch.log"
    p = launch(run_dir, "--transitions", "1000000", "--steps", "1000000", log=log)
    try:
        assert wait_training(log, 120), log.read_text()
        time.sleep(2)
        p.send_signal(getattr(signal, signame))
        rc = p.wait(timeout=180)  # a staged stop: each node flushes, saves and gets its last counters acknowledged
    finally:
        reap([p])
    text = log.read_text()
    assert rc == 130, text
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    # every node stopped cleanly (exit 0, no RCLError), and nothing was lost on the way out:
    # the simulator's last partial batch reached the learner and the bag
    assert summary["exit_codes"] == dict.fromkeys(summary["exit_codes"], 0), summary["exit_codes"]
    assert summary["checks"]["transitions_complete"]["status"] == "ok", summary["checks"]
    assert summary["checks"]["bag_complete"]["status"] == "ok", summary["checks"]
    assert "RCLError" not in "".join((run_dir / "logs" / f).read_text() for f in ("simulator.log", "learner.log"))
    # the learner saved its checkpoint on close, at its last step
    from sm_learner.trainer import Trainer
    learner = summary["node_counters"]["sm_learner"]
    assert learner["final"] == 1
    assert Trainer.load(run_dir / "checkpoint.pt").step_count == int(learner["step"])
    info = bag_summary(run_dir)
    assert info["indexed"] and not info["damaged"], info
    counts = info["message_counts"]
    assert counts[topics.WORLD_DESCRIPTION.absolute] == 1 and counts[topics.TRANSITIONS.absolute] > 0
    reader = BagReader(run_dir)
    n = sum(1 for _ in reader.messages(topics=[topics.TRANSITIONS.absolute]))
    assert n == counts[topics.TRANSITIONS.absolute] and not reader.damaged
    pids = json.loads((run_dir / "pids.json").read_text())
    assert not any(alive(pid) for pid in pids.values())


def test_killed_node_is_reported_and_the_rest_stopped(tmp_path):
    run_dir, log = tmp_path / "run", tmp_path / "launch.log"
    p = launch(run_dir, "--transitions", "1000000", "--steps", "1000000", log=log)
    try:
        assert wait_training(log, 120), log.read_text()
        pids = json.loads((run_dir / "pids.json").read_text())
        os.kill(pids["simulator"], signal.SIGKILL)
        rc = p.wait(timeout=180)  # the staged stop of the rest takes a while on a loaded machine
    finally:
        reap([p])
    text = log.read_text()
    assert rc == 1, text
    assert "node 'simulator' exited with code -9" in text
    assert "failed node(s): simulator" in text
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["failed_nodes"] == ["simulator"]
    assert not any(alive(pid) for pid in pids.values())
    assert bag_summary(run_dir)["indexed"]
