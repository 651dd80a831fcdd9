"""A run's record is complete and says so; faults do not kill nodes nor silence the run.

Real node processes in this test run's ROS domain, reaped by PID.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from sm_msgs_py import topics
from sm_msgs_py.bag import bag_summary
from proc_util import reap
from test_graph import launch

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
    counts = bag_summary(run_dir / "run.mcap")["message_counts"]
    # every topic, from its first message on: the bag against the publishing node's own count
    published = {}
    for node, values in counters.items():
        for key, n in values.items():
            if key.startswith("published.") and node != "sm_recorder":
                topic = key[len("published"):].replace(".", "/")
                published.setdefault(topic, {})[node] = int(n)
    data_topics = {t.absolute for t in topics.ALL_TOPICS} - {topics.DIAGNOSTICS.absolute, topics.SIMULATOR_STATUS.absolute}
    for topic in data_topics:
        if topic == topics.MOTOR_COMMAND.absolute:
            continue  # batched commands in this run
        assert counts.get(topic, 0) == sum(published[topic].values()) > 0, (topic, counts.get(topic), published[topic])
    assert counts[topics.MOTOR_COMMAND_BATCH.absolute] == counters["sm_explorer"]["sent_messages"]
    assert counts[topics.TRANSITIONS.absolute] == counters["sm_simulator"]["published.sm.transitions"]
    # status topics published before the recorder matched are accounted for, exactly
    bag_check = summary["checks"]["bag_complete"]
    early = bag_check["not_recorded_before_match"].get(topics.SIMULATOR_STATUS.absolute, 0)
    assert counts[topics.SIMULATOR_STATUS.absolute] + early == published[topics.SIMULATOR_STATUS.absolute]["sm_simulator"]
    assert summary["sequence_gaps"] == {}
    assert summary["transitions"]["received_by_learner"] == summary["transitions"]["collected"] == 6000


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
