"""Start and reap the OS processes a test owns (by PID, never by name)."""
from __future__ import annotations

import json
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


# ---------------------------------------------------------------------- launcher runs
DOMAINS = ("own", "claim", "test")


def launch(run_dir: Path, *args: str, domain: str = "own", log: Path | None = None) -> subprocess.Popen:
    """Start ``sm-launch --run-dir RUN_DIR ARGS...`` in its own session (reap it with :func:`reap`),
    its console to ``log`` (default ``RUN_DIR.log`` beside the run folder). ``domain``: "own" (none
    exported: the launcher claims a free one), "claim" (a fresh private domain, exported: a robot run
    takes the environment's), "test" (this test run's domain, exported: launchers that must meet)."""
    if domain not in DOMAINS:
        raise ValueError(f"domain={domain!r}: one of {DOMAINS}")
    env = ros_env.child_env(int(os.environ["ROS_DOMAIN_ID"]) if domain == "test" else None)
    if domain == "own":
        env.pop("ROS_DOMAIN_ID", None)
    elif domain == "claim":
        env["ROS_DOMAIN_ID"] = str(ros_env.claim_domain_id())
    log = Path(log) if log is not None else run_dir.parent / f"{run_dir.name}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    handle = open(log, "wb")
    proc = subprocess.Popen([sys.executable, "-m", "sm_learner.experiment.launch", "--run-dir", str(run_dir), *args],
                            cwd=REPO, env=env, stdout=handle, stderr=subprocess.STDOUT, start_new_session=True)
    proc.env = env          # the environment it runs in (its domain): what another command must join
    return proc


class LaunchRun:
    """A finished launcher run: its exit code, its console, its summary.json (None when absent)."""

    def __init__(self, run_dir: Path, returncode: int, log: Path) -> None:
        self.run_dir, self.returncode, self.log = run_dir, returncode, log
        self.output = log.read_text(errors="replace")
        path = run_dir / "summary.json"
        self.summary = json.loads(path.read_text()) if path.exists() else None

    def tail(self, n: int = 3000) -> str:
        return self.output[-n:]


def run_launches(runs: dict[str, tuple[Path, Sequence[str]]], domain: str = "own", timeout: float = 600
                 ) -> dict[str, LaunchRun]:
    """Start every launcher run at once ({name: (run dir, args)}), wait for all, reap them all."""
    procs = {name: (run_dir, launch(run_dir, *args, domain=domain)) for name, (run_dir, args) in runs.items()}
    deadline = time.monotonic() + timeout
    try:
        for run_dir, p in procs.values():
            try:
                p.wait(timeout=max(1.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    finally:
        reap([p for _, p in procs.values()])
    return {name: LaunchRun(run_dir, p.returncode, run_dir.parent / f"{run_dir.name}.log")
            for name, (run_dir, p) in procs.items()}


def run_launch(run_dir: Path, *args: str, domain: str = "own", timeout: float = 600) -> LaunchRun:
    """One launcher run, waited for and reaped."""
    return run_launches({"run": (run_dir, args)}, domain, timeout)["run"]
