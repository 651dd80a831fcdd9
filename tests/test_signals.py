"""SIGINT/SIGTERM are requests the process's own loop checks (sm_msgs_py/signals.py), never an
exception raised wherever the main thread happens to be, e.g. inside rclpy's message conversion,
where pybind11 turned the old handlers' KeyboardInterrupt into
``RuntimeError: Unable to convert call argument '0' to Python object`` and a traceback."""
from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time

import pytest

from proc_util import REPO, reap, start, wait_for
from sm_msgs_py import signals

pytestmark = pytest.mark.integration
PROCS = str(REPO / "tests" / "procs")


def _signal_while_spinning(tmp_path, handler: str, count: int) -> dict:
    log = tmp_path / f"{handler}.log"
    done = tmp_path / f"{handler}.done"
    p = start(["tests/procs/signal_spinner.py", handler, str(done)], log, {"PYTHONPATH": PROCS})
    try:
        assert wait_for(lambda: "ready" in log.read_text(), 60), log.read_text()
        rng = random.Random(7)
        for _ in range(count):               # random instants: inside take, conversion, callback, wait
            p.send_signal(signal.SIGINT)
            time.sleep(rng.uniform(0.0005, 0.004))
        done.touch()
        p.wait(timeout=120)
    finally:
        reap([p])
    lines = [ln for ln in log.read_text().splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if lines else {"log": log.read_text()[-2000:]}


def test_no_signal_raises_inside_rclpy(tmp_path):
    """400 SIGINTs at random instants into a process taking messages as fast as it can: none
    escapes spin_once (the old handlers raised from each one that the handler ran for). Signals
    that arrive before the handler ran merge (POSIX does not queue them), so fewer are counted."""
    out = _signal_while_spinning(tmp_path, "project", 400)
    assert out.get("escaped") == {}, out
    assert 0 < out["signals"] <= 400 and out["taken"] > 0, out


def test_the_same_harness_catches_a_raising_handler(tmp_path):
    """The control: the old handlers' way (raise from the handler) lets exceptions escape rclpy
    calls in the same harness (or kills it with a traceback where one lands outside the harness's
    try), so the test above would see them."""
    out = _signal_while_spinning(tmp_path, "raising", 200)
    assert sum(out.get("escaped", {}).values()) > 0 or "KeyboardInterrupt" in out.get("log", ""), out


CHILD = """
import sys, time
time.sleep(float(sys.argv[1]))          # standing in for the imports before main()
from sm_msgs_py import signals
stop = signals.install()
time.sleep(0.2)
print("requested", stop.requested, "count", stop.count, flush=True)
"""


def test_a_stop_sent_while_a_child_imports_waits_for_its_handlers(tmp_path):
    """A child started under spawn_blocked() holds SIGINT pending until it installs its handlers:
    no KeyboardInterrupt traceback from the middle of an import, and the stop still arrives."""
    log = tmp_path / "child.log"
    with signals.spawn_blocked():
        p = subprocess.Popen([sys.executable, "-c", CHILD, "1.0"], cwd=REPO, stdout=open(log, "wb"),
                             stderr=subprocess.STDOUT, start_new_session=True)
    try:
        time.sleep(0.2)
        p.send_signal(signal.SIGINT)         # while it "imports"
        rc = p.wait(timeout=30)
    finally:
        reap([p])
    text = log.read_text()
    assert rc == 0 and "Traceback" not in text, text
    assert "requested True count 1" in text, text


def test_without_the_block_the_same_child_dies_in_its_import(tmp_path):
    """The control: started plainly, the same SIGINT hits the default handler mid-import. (Started
    as from an interactive shell: a suite run as a background job of a script inherits SIGINT
    ignored, and Python then leaves it ignored, so the child would sleep through it.)"""
    log = tmp_path / "child.log"
    p = subprocess.Popen([sys.executable, "-c", CHILD, "1.0"], cwd=REPO, stdout=open(log, "wb"),
                         stderr=subprocess.STDOUT, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        time.sleep(0.2)
        p.send_signal(signal.SIGINT)
        rc = p.wait(timeout=30)
    finally:
        reap([p])
    assert rc != 0 and "KeyboardInterrupt" in log.read_text()


ESCALATE = """
import time
from sm_msgs_py import signals
stop = signals.install()
print("installed", flush=True)
seen = 0
while True:
    if stop.count != seen:
        seen = stop.count
        print("count", seen, "requested", stop.requested, "hurried", stop.hurried, flush=True)
    time.sleep(0.01)
"""


def test_a_second_signal_hurries_and_a_third_ends_the_process_without_a_traceback(tmp_path):
    log = tmp_path / "esc.log"
    p = subprocess.Popen([sys.executable, "-c", ESCALATE], cwd=REPO, stdout=open(log, "wb"),
                         stderr=subprocess.STDOUT, start_new_session=True)
    try:
        assert wait_for(lambda: "installed" in log.read_text(), 30)
        p.send_signal(signal.SIGINT)
        assert wait_for(lambda: "count 1 requested True hurried False" in log.read_text(), 30), log.read_text()
        p.send_signal(signal.SIGTERM)
        assert wait_for(lambda: "count 2 requested True hurried True" in log.read_text(), 30), log.read_text()
        p.send_signal(signal.SIGINT)
        rc = p.wait(timeout=30)
    finally:
        reap([p])
    assert rc == -signal.SIGINT and "Traceback" not in log.read_text(), (rc, log.read_text())
