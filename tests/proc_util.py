"""Start and reap the OS processes a test owns (by PID, never by name)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

from sm_msgs_py import ros_env

REPO = Path(__file__).resolve().parents[1]


def start(args: Sequence[str], log: Path, extra_env: dict[str, str] | None = None) -> subprocess.Popen:
    """Start ``python args...`` in this test run's ROS domain, output to ``log``."""
    env = ros_env.child_env(int(os.environ["ROS_DOMAIN_ID"]), extra_env)
    handle = open(log, "wb")
    return subprocess.Popen([sys.executable, *args], cwd=REPO, env=env, stdout=handle,
                            stderr=subprocess.STDOUT, start_new_session=True)


def reap(procs: Sequence[subprocess.Popen], grace: float = 10.0) -> None:
    """SIGINT each live process, wait, then SIGKILL what remains; always waits for exit."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def wait_for(predicate, timeout: float, interval: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())
