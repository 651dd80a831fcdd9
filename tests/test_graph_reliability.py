"""A run's record is complete and says so; faults do not kill nodes nor silence the run.

Real node processes in this test run's ROS domain, reaped by PID.
"""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from sm_msgs_py import topics
from sm_msgs_py.bag import bag_summary
from proc_util import reap, wait_for
from test_graph import launch, ros_node, spin_until_all  # noqa: F401 - the fixture

pytestmark = pytest.mark.integration

SMALL = ("--transitions", "6000", "--steps", "300", "-p", "learner.warmup=1000", "-p", "learner.eval_every=100")


def test_the_bag_holds_every_message_every_node_published(tmp_path):
    run_dir, log = tmp_path / "run", tmp_path / "launch.log"
    p = launch(run_dir, *SMALL, log=log)
    try:
        rc = p.wait(timeout=400)
    finally:
        reap([p])
    text = log.read_text()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert rc == 0, text
    assert summary["status"] == "completed"
    assert {n: c["status"] for n, c in summary["checks"].items()} == dict.fromkeys(
        ("metrics_present", "transitions_complete", "bag_complete"), "ok"), summary["checks"]
    assert text.rstrip().endswith("bag_complete ok"), text[-500:]
    counters = summary["node_counters"]
    counts = bag_summary(run_dir)["message_counts"]
    # every topic, from its first message on: the bag against the publishing node's own count
    published = {}
    for node, values in counters.items():
        for key, n in values.items():
            if key.startswith("published.") and node != "sm_recorder":
                topic = key[len("published"):].replace(".", "/")
                published.setdefault(topic, {})[node] = int(n)
    early = {topics.DIAGNOSTICS.absolute, topics.SIMULATOR_STATUS.absolute}
    core = {t.absolute for t in (topics.WORLD_DESCRIPTION, topics.PROBE_MOTOR, topics.PROBE_POSITION,
                                 topics.MOTOR_COMMAND_BATCH, topics.JOINT_STATES, topics.SENSATION, topics.TRANSITIONS,
                                 topics.TRANSLATION, topics.ENCODING, topics.LEARNER_STATUS, topics.METRICS)}
    assert core <= set(published), sorted(published)
    from sm_learner.experiment.checks import STRICT_TOPICS
    strict = {t.absolute for t in STRICT_TOPICS}
    not_recorded = summary["checks"]["bag_complete"]["not_recorded_before_match"]
    for topic in set(published) - early:
        n = sum(published[topic].values())
        if topic in strict:  # the graph's data: every message from the first one on
            assert counts.get(topic, 0) == n, (topic, counts.get(topic), published[topic])
            assert n > 0 or topic == topics.MOTOR_COMMAND.absolute, topic  # batched commands in this run
        else:  # periodic topics that start before exploring (e.g. visualization): exactly accounted
            assert counts.get(topic, 0) + not_recorded.get(topic, 0) == n, (topic, counts.get(topic), n)
    assert counts[topics.MOTOR_COMMAND_BATCH.absolute] == counters["sm_explorer"]["sent_messages"]
    assert counts[topics.TRANSITIONS.absolute] == counters["sm_simulator"]["published.sm.transitions"]
    # status topics published before the recorder matched are accounted for, exactly
    bag_check = summary["checks"]["bag_complete"]
    early = bag_check["not_recorded_before_match"].get(topics.SIMULATOR_STATUS.absolute, 0)
    assert counts[topics.SIMULATOR_STATUS.absolute] + early == published[topics.SIMULATOR_STATUS.absolute]["sm_simulator"]
    assert summary["sequence_gaps"] == {}
    assert summary["transitions"]["received_by_learner"] == summary["transitions"]["collected"] == 6000


def test_a_foreign_publisher_does_not_make_a_complete_run_incomplete(tmp_path):
    """Undecodable bytes on the latched inputs (dropped by the middleware: a gap in the foreign
    writer's numbers), then a conflicting world: the run's own record is complete, so the run
    completes; the foreign publisher is named in summary.json and in the final line."""
    from proc_util import start
    from sm_msgs_py import ros_env

    run_dir, log = tmp_path / "run", tmp_path / "launch.log"
    foreign_log = tmp_path / "foreign.log"
    # The foreign node is up (imports done, waiting for the graph) before the run starts, and the
    # explorer is paced to a few seconds of exploring, so the foreign node joins while the run
    # still explores even on a loaded machine (once, the run had ended before it had joined).
    domain = ros_env.claim_domain_id()
    foreign = start(["tests/procs/foreign_latched_pub.py", "20"], foreign_log, {"ROS_DOMAIN_ID": str(domain)})
    p = None
    try:
        assert wait_for(lambda: "waiting" in foreign_log.read_text(), 60, 0.1), foreign_log.read_text()
        p = launch(run_dir, "--domain-id", str(domain), "--transitions", "6000", "--steps", "2000",
                   "-p", "learner.warmup=1000", "-p", "learner.eval_every=200", "-p", "explorer.rate=1500", log=log)
        rc = p.wait(timeout=600)
    finally:
        reap(([p] if p else []) + [foreign])
    text = log.read_text()
    assert "one conflicting world" in foreign_log.read_text(), (foreign_log.read_text(), text[-2000:])
    summary = json.loads((run_dir / "summary.json").read_text())
    assert rc == 0, text[-3000:]
    assert summary["status"] == "completed", summary["checks"]
    assert summary["transitions"]["received_by_learner"] == summary["transitions"]["collected"] == 6000
    world = topics.WORLD_DESCRIPTION.absolute
    foreign_report = summary["foreign_publishers"]
    assert world in foreign_report, foreign_report
    assert [q["node"] for q in foreign_report[world]["publishers"]] == ["/foreign_node"]
    assert len(foreign_report[world]["publishers"][0]["gid"]) >= 32
    # its 21 messages are in the bag (whether the readers saw a gap in its numbers depends on
    # timing; the verdict over gaps is covered exactly in test_reliability.py)
    assert foreign_report[world]["messages_seen"] == 21, foreign_report
    assert summary["latched_conflicts"].get("sm_learner", 0) >= 1, summary["latched_conflicts"]
    last = text.rstrip().splitlines()[-1]
    assert "bag_complete ok" in last and "foreign publishers" in last and world in last, last


def test_refused_settings_and_a_stall_are_named(tmp_path):
    run_dir, log = tmp_path / "run", tmp_path / "launch.log"
    p = launch(run_dir, "--transitions", "500", log=log)
    try:
        rc = p.wait(timeout=60)
    finally:
        reap([p])
    assert rc == 1 and "--transitions 500 is below the learner's warm-up (learner.warmup=2000)" in log.read_text()
    assert not run_dir.exists()  # refused before anything was created or started
    # no explorer and nobody else to send transitions: the learner waits; the run fails naming it
    p = launch(run_dir, "--nodes", "simulator,learner", "--stall-timeout", "4", log=log)
    try:
        rc = p.wait(timeout=120)
    finally:
        reap([p])
    text = log.read_text()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert rc == 1, text
    assert "stalled: no progress for 4 s: sm_learner waits for transitions (warm-up 0/2000)" in text
    assert summary["status"] == "stalled" and summary["failed_nodes"] == ["sm_learner"]
    assert summary["exit_codes"] == {"simulator": 0, "learner": 0}


def test_faults_leave_every_node_running_and_the_run_honest(tmp_path, ros_node):
    """A foreign publisher (conflicting world, probe grid and positions, NaN/inf status counters, a
    degenerate encoding, random CDR bytes on every subscribed topic), a simulator restart and a
    SIGKILLed recorder: every node keeps serving, the good state stays, the bag reads and repairs."""
    import signal as _signal
    import warnings

    from diagnostic_msgs.msg import DiagnosticArray
    from rosbags.rosbag2 import Reader as RosbagsReader

    from sm_msgs_py import codecs
    from sm_msgs_py.bag import BagDamagedWarning, BagReader, repair
    from proc_util import start
    from test_graph import node_cmd, spin_until

    diags: dict[str, dict] = {}
    metrics: list[dict] = []

    def on_diag(msg):
        for s in msg.status:
            diags[s.name] = {kv.key: float(kv.value) for kv in s.values}

    ros_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, on_diag, topics.DIAGNOSTICS.qos)
    ros_node.create_subscription(DiagnosticArray, topics.METRICS.name,
                                 lambda m: metrics.append(codecs.decode_metrics(m)), topics.METRICS.qos)
    bag_path = tmp_path / "faults.mcap"
    sim_args = node_cmd("sm_sim.nodes.simulator", world="discrete", exploration="MMT", seed=0)
    procs = {
        "recorder": start(node_cmd("sm_msgs_py.nodes.recorder", output=str(bag_path), flush_period=0.5),
                          tmp_path / "recorder.log"),
        "simulator": start(sim_args, tmp_path / "sim.log"),
        "learner": start(node_cmd("sm_learner.nodes.learner", warmup=300, steps=10**9, eval_every=50),
                         tmp_path / "learner.log"),
        "evaluator": start(node_cmd("sm_learner.nodes.evaluator"), tmp_path / "evaluator.log"),
        "explorer": start(node_cmd("sm_sim.nodes.explorer", rate=3000.0, ack_timeout=2.0), tmp_path / "explorer.log"),
    }
    extra = []

    def logs() -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-1500:]}" for p in tmp_path.glob("*.log"))
    try:
        assert spin_until(ros_node, lambda: len(metrics) >= 2, 240), (diags, logs())
        extra.append(start(["tests/procs/fault_pub.py", "20"], tmp_path / "faults.log"))
        count = lambda node, key: diags.get(node, {}).get(key, 0)  # noqa: E731
        unmet = spin_until_all(ros_node, {
            "learner conflicts >= 2": lambda: count("sm_learner", "conflicts") >= 2,
            "evaluator conflicts >= 1": lambda: count("sm_evaluator", "conflicts") >= 1,
            "evaluator degenerate >= 1": lambda: count("sm_evaluator", "degenerate") >= 1,
            "explorer rejected >= 2": lambda: count("sm_explorer", "rejected") >= 2,
            "explorer conflicts >= 1": lambda: count("sm_explorer", "conflicts") >= 1}, 240)
        assert not unmet, (f"never seen: {unmet}", diags, logs())
        reap(extra)  # it repeats its faults until stopped (a late-matching subscriber still gets them)
        extra.clear()
        # the good state stayed: encodings of the simulator's probe grid are still evaluated
        n = len(metrics)
        assert spin_until(ros_node, lambda: len(metrics) >= n + 2 and all(
            np.isfinite(m["Q_p"]) and np.isfinite(m["Q_h"]) for m in metrics[-2:]), 120), (metrics[-3:], logs())
        assert "conflicts with the one accepted first" in (tmp_path / "learner.log").read_text()
        # named, or (on a loaded machine its name can arrive after its first message) said to be unnamed yet
        text = (tmp_path / "learner.log").read_text()
        assert "foreign_node (gid" in text or "a node whose name is not discovered yet (gid" in text, text
        # a restarted simulator: the explorer's flow control rebases and exploring goes on
        procs["simulator"].send_signal(_signal.SIGKILL)
        procs["simulator"].wait(timeout=30)
        procs["simulator"] = start(sim_args, tmp_path / "sim2.log")
        sent = diags["sm_explorer"]["sent_commands"]
        assert spin_until(ros_node, lambda: diags.get("sm_explorer", {}).get("simulator_restarts", 0) >= 1
                          and diags["sm_explorer"]["sent_commands"] > sent + 1000, 180), (diags.get("sm_explorer"), logs())
        for name, p in procs.items():
            assert p.poll() is None, (name, logs())
        for name in ("sm_learner", "sm_evaluator", "sm_explorer", "sm_simulator"):
            assert diags[name].get("unexpected", 0) == 0, (name, diags[name], logs())
        # the recorder dies without warning: the bag reads to its last flushed chunk, and repairs
        written = diags["sm_recorder"]["messages_written"]

        def readable() -> int:  # what the bag file holds so far (the recorder flushes every 0.5 s)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", BagDamagedWarning)
                try:
                    return sum(1 for _ in BagReader(bag_path).messages(decode=False))
                except Exception:  # noqa: BLE001 - a chunk being written: read again
                    return 0
        assert wait_for(lambda: readable() >= written, 120, 0.5), (readable(), written, logs())
        procs["recorder"].send_signal(_signal.SIGKILL)
        procs["recorder"].wait(timeout=30)
    finally:
        reap(list(procs.values()) + extra)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagDamagedWarning)
        reader = BagReader(bag_path)
        got = sum(1 for _ in reader.messages(decode=False))
    assert not reader.indexed and got >= written, (got, written)
    report = repair(bag_path)
    with RosbagsReader(report["output"]) as rb:
        assert rb.message_count == got
        assert {c.topic for c in rb.connections} >= {topics.TRANSITIONS.absolute, topics.PROBE_MOTOR.absolute}
