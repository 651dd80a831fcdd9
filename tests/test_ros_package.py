"""The stack as a ROS user meets it: namespaces, one domain shared by two stacks, params files,
remaps, typed -p, bag folders, and latched latest values for late joiners.

Every process is started by this test run and reaped by PID.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float32MultiArray

from sm_msgs_py import codecs, ros_env, topics
from sm_msgs_py.bag import bag_summary, read_bag_metadata
from proc_util import REPO, launch, reap, start

pytestmark = pytest.mark.integration


def _launch(run_dir, namespace, *extra, log):
    return launch(run_dir, "--namespace", namespace, "--nodes", "recorder,simulator,learner,explorer",
                  "--transitions", "1500", "--status-period", "5", "-p", "learner.warmup=300",
                  "-p", "learner.eval_every=20", *extra, domain="test", log=log)   # an exported domain: both stacks in it


def test_two_stacks_in_one_domain_under_two_namespaces_do_not_see_each_other(tmp_path):
    domain = os.environ["ROS_DOMAIN_ID"]
    user_params = tmp_path / "user.yaml"
    user_params.write_text("/**/sm_learner:\n  ros__parameters:\n    steps: 40\n")
    a_dir, b_dir = tmp_path / "a", tmp_path / "b"
    procs = [
        _launch(a_dir, "robot_a", "--steps", "60", "-p", "learner.checkpoint=''", "-p", "simulator.flush_period=1",
                log=tmp_path / "a.log"),
        _launch(b_dir, "/robot_b/", "--steps", "60", "--params-file", str(user_params),
                "-r", "learner:sm/encoding:=sm/encoding_remapped", log=tmp_path / "b.log"),
    ]
    try:
        rcs = [p.wait(timeout=240) for p in procs]
    finally:
        reap(procs)
    logs = {k: (tmp_path / f"{k}.log").read_text(errors="replace") for k in "ab"}
    assert rcs == [0, 0], logs
    for k in "ab":
        assert f"export ROS_DOMAIN_ID={domain} " in logs[k], logs[k]  # the exported domain, and the join line
    a, b = (json.loads((d / "summary.json").read_text()) for d in (a_dir, b_dir))
    # Each learner received exactly its own simulator's transitions, not the other stack's.
    for s in (a, b):
        assert s["transitions"]["collected"] == 1500 and s["transitions"]["received_by_learner"] == 1500, s
    # The user's params file set B's steps; -p (after it in precedence) and the flags set A's.
    assert a["final"]["step"] == 60 and b["final"]["step"] == 40
    # -p learner.checkpoint='' switched A's checkpoint off; B kept the default one.
    assert not (a_dir / "checkpoint.pt").exists() and a["paths"]["checkpoint"] is None
    assert (b_dir / "checkpoint.pt").is_file()
    # The run's own params files: one per node, typed, in ROS 2's form, for any namespace.
    learner_a = yaml.safe_load((a_dir / "params" / "learner.yaml").read_text())
    assert learner_a == {"/**/sm_learner": {"ros__parameters": learner_a["/**/sm_learner"]["ros__parameters"]}}
    pa = learner_a["/**/sm_learner"]["ros__parameters"]
    assert pa["checkpoint"] == "" and pa["steps"] == 60 and pa["warmup"] == 300
    sim_a = yaml.safe_load((a_dir / "params" / "simulator.yaml").read_text())["/**/sm_simulator"]["ros__parameters"]
    assert sim_a["flush_period"] == 1
    commands = (a_dir / "params" / "commands.sh").read_text()
    assert "--params-file" in commands and "__ns:=/robot_a" in commands
    # Each bag folder holds only its own namespace's topics, counted as the MCAP holds them.
    for d, ns in ((a_dir, "/robot_a/"), (b_dir, "/robot_b/")):
        info = read_bag_metadata(d)
        names = [t["topic_metadata"]["name"] for t in info["topics_with_message_count"]]
        assert names and all(n.startswith(ns) for n in names), names
        counts = bag_summary(d)["message_counts"]
        assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == counts
        assert counts[ns + topics.WORLD_DESCRIPTION.name] == 1
    # B's learner published its encoding under the remapped name: B's recorder (on the contract
    # name) got none, A's got its own.
    assert bag_summary(b_dir)["message_counts"].get("/robot_b/" + topics.ENCODING.name, 0) == 0
    assert bag_summary(a_dir)["message_counts"]["/robot_a/" + topics.ENCODING.name] > 0


def test_latest_status_and_encoding_reach_a_late_joiner_and_volatile_subscribers(tmp_path):
    ns = "late"
    ros = ["--ros-args", "-r", f"__ns:=/{ns}"]
    procs = [
        start(["-m", "sm_sim.nodes.simulator", *ros, "-p", "exploration:=MM"], tmp_path / "sim.log"),
        start(["-m", "sm_learner.nodes.learner", *ros, "-p", "steps:=30", "-p", "warmup:=200",
               "-p", "eval_every:=10"], tmp_path / "learner.log"),
    ]
    rclpy.init()
    node = rclpy.create_node("test_late_joiner", namespace=ns)
    try:
        early: list[dict] = []  # an existing volatile subscriber (the old contract) still matches
        volatile = node.create_subscription(DiagnosticArray, topics.LEARNER_STATUS.name,
                                            lambda m: early.append(codecs.decode_metrics(m)), topics.STATUS_QOS)
        deadline = time.monotonic() + 60
        while node.count_subscribers(topics.MOTOR_COMMAND_BATCH.name) < 1 or \
                node.count_subscribers(topics.TRANSITIONS.name) < 1:
            rclpy.spin_once(node, timeout_sec=0.1)
            assert time.monotonic() < deadline, ("the graph did not come up: command-batch readers "
                                                 f"{node.count_subscribers(topics.MOTOR_COMMAND_BATCH.name)}, "
                                                 f"transitions readers {node.count_subscribers(topics.TRANSITIONS.name)}")
        procs.append(start(["-m", "sm_sim.nodes.explorer", *ros, "-p", "transitions:=600"], tmp_path / "exp.log"))
        while not (early and early[-1].get("done") == 1.0):
            rclpy.spin_once(node, timeout_sec=0.1)
            assert time.monotonic() < deadline + 60, (early[-3:], (tmp_path / "learner.log").read_text()[-2000:])
        assert early[-1]["step"] == 30 and volatile is not None
        time.sleep(1.0)  # the learner is done: nothing new is published from now on
        late_status: list[dict] = []
        late_encoding = []
        node.create_subscription(DiagnosticArray, topics.LEARNER_STATUS.name,
                                 lambda m: late_status.append(codecs.decode_metrics(m)),
                                 topics.LEARNER_STATUS.subscription_qos())
        node.create_subscription(Float32MultiArray, topics.ENCODING.name,
                                 lambda m: late_encoding.append(codecs.decode_matrix(m, "probe", "encoding")),
                                 topics.ENCODING.subscription_qos())
        t_end = time.monotonic() + 10
        while time.monotonic() < t_end and not (late_status and late_encoding):
            rclpy.spin_once(node, timeout_sec=0.1)
        # only the latest (depth 1): the final status with done, and the final encoding
        assert [s["done"] for s in late_status] == [1.0] and late_status[0]["step"] == 30, late_status
        assert len(late_encoding) == 1 and late_encoding[0].shape[1] == 3
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        reap(procs)


def test_a_probe_grid_that_arrives_after_the_last_step_still_gets_the_final_encoding(tmp_path):
    """The cause of the late-joiner test's one failure (the late encoding subscriber got nothing):
    with 30 steps the learner can finish before the simulator's latched probe grid reaches it on
    a busy machine, and it then published no encoding at all (only at evaluations, and at done
    only if that step was not reported yet). Now the final encoding follows the probe grid."""
    import numpy as np
    from std_msgs.msg import String
    ns = "lateprobe"
    learner = start(["-m", "sm_learner.nodes.learner", "--ros-args", "-r", f"__ns:=/{ns}", "-p", "steps:=30",
                     "-p", "warmup:=100", "-p", "eval_every:=10", "-p", "checkpoint:=''"], tmp_path / "learner.log")
    rclpy.init()
    node = rclpy.create_node("test_late_probe", namespace=ns)
    try:
        world = node.create_publisher(String, topics.WORLD_DESCRIPTION.name, topics.LATCHED_QOS)
        probe = node.create_publisher(Float32MultiArray, topics.PROBE_MOTOR.name, topics.LATCHED_QOS)
        trans = node.create_publisher(Float32MultiArray, topics.TRANSITIONS.name, topics.STREAM_QOS)
        status, encodings = [], []
        node.create_subscription(DiagnosticArray, topics.LEARNER_STATUS.name,
                                 lambda m: status.append(codecs.decode_metrics(m)), topics.LEARNER_STATUS.subscription_qos())
        node.create_subscription(Float32MultiArray, topics.ENCODING.name,
                                 lambda m: encodings.append(codecs.decode_matrix(m, "probe", "encoding")),
                                 topics.ENCODING.subscription_qos())
        world.publish(codecs.encode_world_description(dict(
            world="discrete", joint_names=["m1", "m2", "m3"], motor_low=[0.0, 0.0, 0.0], motor_high=[4.0, 4.0, 4.0],
            sensation_kind="abstract", sensation_size=4, seed=0)))
        deadline = time.monotonic() + 60
        while trans.get_subscription_count() < 1:
            rclpy.spin_once(node, timeout_sec=0.05)
            assert time.monotonic() < deadline, "the learner never subscribed"
        rng = np.random.default_rng(0)
        trans.publish(codecs.encode_transitions(*(rng.uniform(0, 4, (200, w)).astype(np.float32) for w in (3, 4, 3, 4))))
        while not (status and status[-1].get("done") == 1.0):
            rclpy.spin_once(node, timeout_sec=0.05)
            assert time.monotonic() < deadline + 60, (status[-3:], (tmp_path / "learner.log").read_text()[-2000:])
        assert status[-1]["step"] == 30 and not encodings   # no probe grid yet: nothing to encode
        probe.publish(codecs.encode_matrix(rng.uniform(0, 4, (8, 3)), "probe", "motor"))
        while not encodings:
            rclpy.spin_once(node, timeout_sec=0.05)
            assert time.monotonic() < deadline + 120, (tmp_path / "learner.log").read_text()[-2000:]
        assert encodings[0].shape == (8, 3)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        reap([learner])


def test_a_node_binds_itself_to_its_launcher_without_preexec_fn(tmp_path):
    """The launcher starts nodes without preexec_fn; each node binds itself (PR_SET_PDEATHSIG)
    before rclpy.init, so a launcher killed with SIGKILL still takes its nodes with it."""
    import signal
    child_pid_file = tmp_path / "child.pid"
    parent_code = (
        "import os, subprocess, sys, time\n"
        "from sm_msgs_py import ros_env\n"
        "env = ros_env.child_env(int(os.environ['ROS_DOMAIN_ID']), {ros_env.PARENT_PID_VAR: str(os.getpid())})\n"
        "p = subprocess.Popen([sys.executable, '-m', 'sm_sim.nodes.simulator'], env=env, start_new_session=True,\n"
        f"                     stdout=open({str(tmp_path / 'sim.log')!r}, 'wb'), stderr=subprocess.STDOUT)\n"
        f"open({str(child_pid_file)!r}, 'w').write(str(p.pid))\n"
        "time.sleep(600)\n")
    parent = subprocess.Popen([sys.executable, "-c", parent_code], cwd=REPO, env=ros_env.child_env(
        int(os.environ["ROS_DOMAIN_ID"])), start_new_session=True)
    child = None
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "sim.log").exists() or "world=" not in (tmp_path / "sim.log").read_text():
            assert time.monotonic() < deadline and parent.poll() is None, "simulator did not start"
            time.sleep(0.2)
        child = int(child_pid_file.read_text())
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 20
        while True:  # the simulator is the dead launcher's child, reaped by init once it exits
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            assert time.monotonic() < deadline, "the node outlived its launcher"
            time.sleep(0.2)
    finally:
        reap([parent])
        if child is not None:
            try:
                os.kill(child, signal.SIGKILL)
            except ProcessLookupError:
                pass
    # and a node whose launcher is already gone does not start at all
    gone = subprocess.run([sys.executable, "-c", "from sm_msgs_py import ros_env; ros_env.bind_to_parent()"],
                          cwd=REPO, env={**ros_env.child_env(None), ros_env.PARENT_PID_VAR: "1"},
                          capture_output=True, text=True, timeout=60)
    assert gone.returncode == 1 and "launcher (pid 1) is gone" in gone.stderr
