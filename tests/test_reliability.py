"""Loss accounting, flow-control recovery, refused settings, stall naming, summary checks and
crash consistency of bags (a writer SIGKILLed at random moments; repair read by mcap and rosbags)."""
from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from std_msgs.msg import String

from sm_msgs_py import bag, codecs, topics
from sm_msgs_py.reliability import SequenceTracker, per_topic, topic_key
from sm_learner.experiment import checks as launch_checks
from sm_sim.babbling import FlowControl
from proc_util import REPO, reap


# ---------------------------------------------------------------------- sequence numbers
def test_sequence_tracker_counts_gaps_and_late_matches():
    t = SequenceTracker()
    for s in (1, 2, 3, 6, 7):          # 4 and 5 lost
        t.see("/a", s)
    assert t.gaps["/a"] == 2 and t.missed_before_first["/a"] == 0 and t.received["/a"] == 5
    for s in (10, 11, 12):             # a second publisher we matched late: 9 missed, no gap
        t.see("/b", s)
    assert t.gaps["/b"] == 0 and t.missed_before_first["/b"] == 9
    for s in (1, 2):                   # a restarted publisher opens a new stream
        t.see("/a", s)
    assert t.gaps["/a"] == 2 and t.missed_before_first["/a"] == 0
    t.see("/a", None)                  # no number from the middleware: counted, not checked
    assert t.received["/a"] == 8
    # stream keys (the recorder's DiagnosticStatus names) keep publishers apart exactly
    for name, seqs in (("x", (5, 6, 7)), ("y", (1, 2, 4))):
        for s in seqs:
            t.see("/diagnostics", s, name)
    assert t.by_stream[("/diagnostics", "x")]["missed_before_first"] == 4
    assert t.by_stream[("/diagnostics", "y")]["gaps"] == 1
    assert per_topic({topic_key("gaps", "/sm/ground_truth/translation"): 3, "other": 1}, "gaps") == {
        "/sm/ground_truth/translation": 3}


# ---------------------------------------------------------------------- explorer flow control
def _ack(fc, messages, commands, attempted, valid, now):
    return fc.report(dict(messages=messages, commands=commands, attempted=attempted, valid=valid), now)


def test_flow_control_recovers_from_a_restarted_simulator():
    fc = FlowControl(window=4)
    _ack(fc, 0, 0, 0, 0, 0.0)
    for _ in range(4):
        fc.sent(100, 0.0)
    _ack(fc, 2, 200, 100, 100, 0.1)
    assert fc.in_flight == 2 and fc.can_send()
    fc.sent(100, 0.2)
    fc.sent(100, 0.2)
    assert not fc.can_send()
    warning = _ack(fc, 0, 0, 0, 0, 0.3)     # a new simulator: its counters start again
    assert "restarted" in warning and fc.restarts == 1
    assert fc.in_flight == 0 and fc.can_send()
    assert fc.total("valid") == 100        # what the first simulator collected still counts
    fc.sent(100, 0.4)
    _ack(fc, 1, 100, 50, 50, 0.5)
    assert fc.total("valid") == 150 and fc.in_flight == 0
    assert fc.needed(1000) == 2 * (1000 - 150)


def test_flow_control_reopens_after_a_lost_message_and_corrects_late_acks():
    fc = FlowControl(window=2, ack_timeout=1.0)
    _ack(fc, 0, 0, 0, 0, 0.0)
    fc.sent(10, 0.0)
    fc.sent(10, 0.0)
    _ack(fc, 1, 10, 5, 5, 0.2)             # one processed, the other never arrives
    assert not fc.can_send() or fc.in_flight == 1
    assert fc.check_timeout(0.9) == ""
    warning = fc.check_timeout(1.5)
    assert "presumed lost" in warning and fc.in_flight == 0 and fc.lost_messages == 1
    fc.sent(10, 1.5)
    _ack(fc, 3, 30, 15, 15, 1.6)           # the "lost" one was only late: the estimate goes back
    assert fc.lost_messages == 0 and fc.in_flight == 0 and fc.commands_in_flight == 0


# ---------------------------------------------------------------------- launcher decisions
def _config(**learner):
    return {"learner": {"warmup": 2000, **learner}, "explorer": {"window": 20}}


def test_impossible_settings_are_refused_naming_them(tmp_path):
    nodes = ["recorder", "simulator", "learner", "evaluator", "explorer"]
    with pytest.raises(SystemExit, match=r"--transitions 500 is below the learner's warm-up \(learner.warmup=2000\)"):
        launch_checks.refuse_impossible(_config(), 500, nodes)
    ok = _config(warmup=100)
    launch_checks.refuse_impossible(ok, 500, nodes)
    missing = str(tmp_path / "nope.pt")
    with pytest.raises(SystemExit, match=r"learner.resume=true but learner.checkpoint='.*nope.pt' does not exist"):
        launch_checks.refuse_impossible(_config(warmup=100, resume=True, checkpoint=missing), 500, nodes)
    # without an explorer the transitions target is not this side's business
    launch_checks.refuse_impossible(_config(), 500, ["learner"])


def test_stall_names_the_waiting_node():
    w = launch_checks.StallWatch(5.0, now=0.0)
    diag = {"sm_learner": {"received": 500, "step": 0}, "sm_simulator": {"commands": 1000}}
    waiting = {"sm_learner": "transitions (warm-up 500/2000)", "sm_simulator": "", "sm_explorer": ""}
    assert w.check(diag, waiting, 1.0) is None
    assert w.check(diag, waiting, 4.0) is None
    node, text = w.check(diag, waiting, 6.5)
    assert node == "sm_learner" and "sm_learner waits for transitions (warm-up 500/2000)" in text
    diag["sm_simulator"]["commands"] = 1200  # progress resets the clock
    assert w.check(diag, waiting, 7.0) is None


def test_transition_check_compares_received_with_collected():
    present = ["simulator", "learner"]
    sim = {"valid": 1000, "published": 1000, "final": 1}
    good = launch_checks.check_transitions(present, {"sm_simulator": sim, "sm_learner": {"received": 1000, "final": 1}})
    assert good["status"] == "ok"
    bad = launch_checks.check_transitions(present, {"sm_simulator": sim, "sm_learner": {
        "received": 900, "final": 1, topic_key("gaps", topics.TRANSITIONS.absolute): 1}})
    assert bad["status"] == "failed" and "received 900 of 1000" in bad["detail"] and "1 /sm/transitions" in bad["detail"]
    assert launch_checks.check_metrics(["learner", "evaluator"], {"Q_p": None, "Q_h": None}, 0)["status"] == "failed"
    assert launch_checks.check_metrics(["learner", "evaluator"], {"Q_p": 0.1, "Q_h": float("nan")}, 3)["status"] == "failed"
    assert launch_checks.check_metrics(["learner"], {}, 0)["status"] == "skipped"


def test_bag_check_leaves_a_foreign_publishers_gaps_to_it_and_keeps_the_runs_own_decisive():
    world, transitions = topics.WORLD_DESCRIPTION.absolute, topics.TRANSITIONS.absolute
    summary = {"indexed": True, "damaged": False, "message_counts": {world: 22, transitions: 60}}
    diagnostics = {"sm_simulator": {topic_key("published", world): 1, topic_key("published", transitions): 60}}
    report = {"recorded": {world: 22, transitions: 60}, "pending_topics": [], "by_publisher": {},
              "per_topic": {world: {"received": 22, "gaps": 19, "missed_before_first": 0},
                            transitions: {"received": 60, "gaps": 0, "missed_before_first": 0}},
              "publishers": {world: {"01aa": "/sm_simulator", "02bb": "/foreign_node"},
                             transitions: {"03cc": "/sm_simulator"}}}
    verdict = launch_checks.judge_bag(Path("bag"), summary, report, diagnostics)
    assert verdict["status"] == "ok", verdict
    assert verdict["foreign_publishers"] == {world: {"publishers": [{"node": "/foreign_node", "gid": "02bb"}],
                                                     "messages_seen": 21, "gaps": 19}}
    # the same gaps where only the run's own nodes publish: the recording lost messages
    own_only = dict(report, publishers={world: {"01aa": "/sm_simulator"}})
    verdict = launch_checks.judge_bag(Path("bag"), summary, own_only, diagnostics)
    assert verdict["status"] == "failed" and "sequence gaps in the recording" in verdict["detail"], verdict
    # a foreign publisher does not excuse the run's own messages missing from the bag
    short = dict(summary, message_counts={world: 22, transitions: 59})
    verdict = launch_checks.judge_bag(Path("bag"), short, dict(report, publishers={
        **report["publishers"], transitions: {"03cc": "/sm_simulator", "04dd": "/foreign_node"}}), diagnostics)
    assert verdict["status"] == "failed" and f"{transitions}: 59 of 60" in verdict["detail"], verdict
    # in a namespace, the run's nodes are the namespaced ones
    assert launch_checks.own_node("/robot1/sm_simulator", "/robot1")
    assert not launch_checks.own_node("/sm_simulator", "/robot1") and not launch_checks.own_node("/robot1/x", "/robot1")


# ---------------------------------------------------------------------- crash consistency
def _indices(path: Path) -> list[int]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bag.BagDamagedWarning)
        return [int(m.message.data[:8]) for m in bag.BagReader(path).messages()]


def test_bag_killed_at_random_moments_reads_to_the_last_chunk_and_repairs(tmp_path):
    from rosbags.rosbag2 import Reader as RosbagsReader

    rng = random.Random(10)
    for k in range(3):
        path = tmp_path / f"kill{k}.mcap"
        log = tmp_path / f"kill{k}.log"
        p = subprocess.Popen([sys.executable, "tests/procs/bag_writer_kill.py", str(path), "0.2"], cwd=REPO,
                             stdout=open(log, "wb"), stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 60
            while "flushed" not in log.read_text() and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(rng.uniform(0.1, 1.5))
            p.send_signal(signal.SIGKILL)
            p.wait(timeout=10)
        finally:
            reap([p])
        flushed = max(int(line.split()[1]) for line in log.read_text().split("\n") if line.startswith("flushed"))
        got = _indices(path)
        # an intact prefix, holding at least everything flushed before the kill
        assert got == list(range(len(got))) and len(got) >= flushed, (len(got), flushed)
        reader = bag.BagReader(path)
        assert not reader.indexed
        report = bag.repair(path)
        out = Path(report["output"])
        assert out == tmp_path / "repaired" / path.name and report["messages"] == len(got)
        assert _indices(out) == got
        with open(out, "rb") as f:  # the mcap library's own indexed reader
            r = make_reader(f)
            summary = r.get_summary()
            assert summary.statistics.message_count == len(got) and summary.chunk_indexes
            assert sum(1 for _ in r.iter_messages()) == len(got)
        with RosbagsReader(out) as rb:  # an independent reader
            assert rb.message_count == len(got)
            assert [c.msgtype for c in rb.connections] == ["std_msgs/msg/String"]
        assert json.loads(bag.BagReader(out).metadata()["sm_bag.repair"]["source_damaged"]) in (True, False)


def test_sm_bag_cli_repairs_a_folder_and_replay_reads_the_damaged_file(tmp_path):
    from sm_learner.experiment.replay import load_bags

    src = tmp_path / "run"
    src.mkdir()
    path = src / "run_0.mcap"
    with bag.BagWriter(path, chunk_size=4096) as w:
        w.add_topic(topics.TRANSITIONS.name, topics.TRANSITIONS.type, topics.STREAM_QOS)
        for i in range(40):
            z = np.full((10, 3), i, np.float32)
            w.write(topics.TRANSITIONS.name, codecs.encode_transitions(z, z[:, :2], z, z[:, :2]), 1000 + i)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])  # a crash: no summary, a partial chunk
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        contents = load_bags(src)
    n = len(contents.data)
    assert 0 < n < 400 and n % 10 == 0 and contents.damage
    res = subprocess.run([sys.executable, "-m", "sm_msgs_py.bag", "repair", str(src)], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert f"{n // 10} message(s)" in res.stdout and "damaged" in res.stdout
    fixed = src / "repaired" / "run_0.mcap"
    assert bag.BagReader(fixed).indexed and bag.bag_summary(fixed)["message_counts"][topics.TRANSITIONS.absolute] == n // 10
    assert bag.bag_files(src) == [path]  # the copy is not part of the bag folder


def test_learner_refuses_resume_without_its_checkpoint(tmp_path):
    """resume=true with a mistyped checkpoint path is an error naming it, never a silent fresh start."""
    missing = tmp_path / "typo.pt"
    log = tmp_path / "learner.log"
    from proc_util import start
    p = start(["-m", "sm_learner.nodes.learner", "--ros-args", "-p", "resume:=true", "-p", f"checkpoint:={missing}"], log)
    try:
        rc = p.wait(timeout=120)
    finally:
        reap([p])
    text = log.read_text()
    assert rc == 2, text
    assert f"parameter checkpoint='{missing}'" in text and "does not exist" in text, text
