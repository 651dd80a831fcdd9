"""Stops at random instants of a busy graph: the launcher signalled (scripts/stress_signals.py, whose
full 30-run form is reported in README), and each node signalled alone, while the graph runs at
the demo's full rate. Every process must end by its own orderly stop: exit 0, no traceback."""
from __future__ import annotations

import json
import random
import re
import signal
import subprocess
import sys
import time

import pytest

from proc_util import REPO, reap, start, wait_for
from sm_msgs_py.bag import bag_summary

pytestmark = pytest.mark.integration


def test_sigterm_to_the_launcher_at_a_random_instant_is_an_orderly_stop(tmp_path):
    out = subprocess.run([sys.executable, "scripts/stress_signals.py", "--runs", "1", "--signals", "SIGTERM",
                          "--seed", str(random.SystemRandom().randrange(10**6)), "--out", str(tmp_path)],
                         cwd=REPO, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["ok"] == 1 and not result["failures"], result


def _node(module: str, log, **params):
    args = ["-m", module, "--ros-args"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    return start(args, log)


def test_each_node_signalled_alone_at_a_random_instant_stops_cleanly(tmp_path):
    """The demo's nodes at full traffic; then, in a random order and at random instants, each gets
    SIGINT or SIGTERM on its own (no launcher staging the stop): each exits 0 with no traceback in
    its log, and the recorder's bag is indexed and undamaged."""
    rng = random.Random()
    bag = tmp_path / "bag"
    procs = {
        "recorder": _node("sm_msgs_py.nodes.recorder", tmp_path / "recorder.log", output=str(bag)),
        "simulator": _node("sm_sim.nodes.simulator", tmp_path / "simulator.log", world="discrete", exploration="MMT"),
        "learner": _node("sm_learner.nodes.learner", tmp_path / "learner.log", warmup=500, steps=1000000,
                         eval_every=50, checkpoint=str(tmp_path / "ck.pt")),
        "evaluator": _node("sm_learner.nodes.evaluator", tmp_path / "evaluator.log"),
    }
    try:
        assert wait_for(lambda: "world=" in (tmp_path / "simulator.log").read_text(), 90)
        procs["explorer"] = _node("sm_sim.nodes.explorer", tmp_path / "explorer.log", transitions=100000000)
        assert wait_for(lambda: re.search(r"normalisation fixed", (tmp_path / "learner.log").read_text()), 120), \
            (tmp_path / "learner.log").read_text()[-2000:]
        order = list(procs)
        rng.shuffle(order)
        order.remove("recorder")
        order.append("recorder")        # last, so its bag can be read at the end
        for name in order:
            time.sleep(rng.uniform(0.05, 1.5))
            sig = rng.choice([signal.SIGINT, signal.SIGTERM])
            procs[name].send_signal(sig)
            try:
                rc = procs[name].wait(timeout=60)
            except subprocess.TimeoutExpired:
                rc = None
            text = (tmp_path / f"{name}.log").read_text(errors="replace")
            assert rc == 0, (name, sig.name, rc, text[-3000:])
            assert "Traceback" not in text, (name, sig.name, text[text.index("Traceback"):][:3000])
    finally:
        reap(list(procs.values()))
    info = bag_summary(bag)
    assert info["indexed"] and not info["damaged"], info
