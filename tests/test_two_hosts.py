"""Two "hosts" in network namespaces this test creates: the learner on one, the rest of the graph
on the other, discovery SUBNET over a veth pair with addresses the test assigns. The link goes down
for a few seconds mid-run; reliable QoS must deliver every transition afterwards (or the loss must
be detected and reported). Skipped, with the reason, where namespaces cannot be created.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sm_msgs_py import ros_env
from proc_util import REPO, reap, wait_for

pytestmark = pytest.mark.integration

SUBNET = "10.213.{k}.{host}"  # private addresses, only ever inside the test's own namespaces


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=20)


@pytest.fixture
def two_hosts():
    """(namespace A, namespace B, device in A): a veth pair, 10.213.k.1/24 and .2/24, link up."""
    if shutil.which("ip") is None:
        pytest.skip("network namespaces: the `ip` tool is not installed")
    k = os.getpid() % 250 + 1
    a, b = f"sm_i10a_{os.getpid()}", f"sm_i10b_{os.getpid()}"
    va, vb = f"smva{os.getpid() % 100000}", f"smvb{os.getpid() % 100000}"
    created = []
    try:
        for ns in (a, b):
            _ip("netns", "add", ns)
            created.append(ns)
        _ip("link", "add", va, "type", "veth", "peer", "name", vb)
        _ip("link", "set", va, "netns", a)
        _ip("link", "set", vb, "netns", b)
        for ns, dev, host in ((a, va, 1), (b, vb, 2)):
            _ip("-n", ns, "addr", "add", SUBNET.format(k=k, host=host) + "/24", "dev", dev)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)  # DDS discovery multicast
    except (subprocess.CalledProcessError, OSError) as exc:
        for ns in created:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        reason = getattr(exc, "stderr", "") or str(exc)
        print(f"skipping: cannot create network namespaces here: {reason.strip()}")
        pytest.skip(f"cannot create network namespaces here: {reason.strip()}")
    try:
        yield a, b, va
    finally:
        for ns in created:  # deleting a namespace deletes its end of the veth pair, and so the pair
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def _start_in(ns: str, args: list[str], log: Path) -> subprocess.Popen:
    env = ros_env.child_env(int(os.environ["ROS_DOMAIN_ID"]), {
        "SM_DISCOVERY": "SUBNET",
        # the two namespaces share /dev/shm: UDP only, so the traffic really crosses the veth link
        "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"})
    env.pop("SM_PARENT_PID", None)
    ros_env.configure(env)
    return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, *args], cwd=REPO, env=env,
                            stdout=open(log, "wb"), stderr=subprocess.STDOUT, start_new_session=True)


OUTAGE_S = float(os.environ.get("SM_TEST_OUTAGE_S", "4"))  # 10 s checked by hand (see README)


def test_link_down_mid_run_loses_nothing_and_the_run_completes(tmp_path, two_hosts):
    """The link goes down for 4 s while transitions stream and the learner trains on the other
    host: every transition arrives afterwards, and so does every encoding and status the remote
    learner published meanwhile (its latest-value writers hold what an unacknowledging reader has
    not got yet), so the bag is complete and the robot side ends 'completed', exit 0."""
    a, b, dev_a = two_hosts
    domain = os.environ["ROS_DOMAIN_ID"]
    learner = _start_in(a, ["-m", "sm_learner.nodes.learner", "--ros-args", "-p", "steps:=8000",
                            "-p", "warmup:=500", "-p", "eval_every:=200"], tmp_path / "learner.log")
    run_dir, log = tmp_path / "robot", tmp_path / "robot.log"
    robot = _start_in(b, ["-m", "sm_learner.experiment.launch", "--run-dir", str(run_dir), "--status-period", "0.5",
                          "--domain-id", domain, "--discovery", "SUBNET", "--nodes", "recorder,simulator,evaluator,explorer",
                          "--wait-for", "learner", "--transitions", "10000", "--steps", "8000",
                          "-p", "explorer.rate=4000"], log)
    procs = [robot, learner]
    try:
        # the learner trains across the link: then cut it
        assert wait_for(lambda: re.search(r"step [1-9]\d*/", log.read_text(errors="replace")), 240, 0.2), \
            log.read_text()[-3000:]
        _ip("-n", a, "link", "set", dev_a, "down")
        time.sleep(OUTAGE_S)
        _ip("-n", a, "link", "set", dev_a, "up")
        rc = robot.wait(timeout=300)     # it ends by itself when the remote learner is done
    finally:
        reap(procs)
    text = log.read_text(errors="replace")
    summary = json.loads((run_dir / "summary.json").read_text())
    checks = summary["checks"]
    print(f"link down {OUTAGE_S:g} s mid-run: {checks['transitions_complete']}; {checks['bag_complete']['detail']}")
    assert rc == 0 and summary["status"] == "completed", (rc, summary["status"], text[-3000:],
                                                           (tmp_path / "learner.log").read_text()[-2000:])
    tr = checks["transitions_complete"]
    assert tr["status"] == "ok" and tr["collected"] == 10000 and tr["received_by_learner"] == 10000 and tr["gaps"] == 0
    bag = checks["bag_complete"]
    assert bag["status"] == "ok" and not bag["gaps"], bag
    # the learner's points of the learning curve, all in the bag (published during the outage too)
    for topic in ("/sm/encoding", "/sm/learner/status"):
        assert bag["recorded"][topic] >= bag["published"][topic] > 8000 // 200 // 2, (topic, bag)
    assert summary["final"]["step"] == 8000
