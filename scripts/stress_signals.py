#!/usr/bin/env python3
"""Stop a busy graph at random instants, many times, and check every stop was orderly.

Each run starts ``sm-launch`` (the demo's discrete world, MMT, its default rates), waits until the
learner trains (the graph at full traffic), waits a random delay, then sends the signal: to the
launcher (``--target launcher``, SIGINT and/or SIGTERM), or to one node alone (``--target NODE``;
the launcher is then stopped with SIGINT once that node has exited). Every run must end with:

* the launcher's exit code 130 (1 when a node other than the explorer was stopped alone: the
  launcher reports it and stops the rest), status ``interrupted`` (``failed``), summary.json written;
* every node's exit code 0, and no ``Traceback`` in any log;
* the bag indexed and undamaged; and complete (``bag_complete`` and ``transitions_complete`` ok),
  except where the node stopped alone is the recorder (what was published after it stopped is
  not in the bag) or the learner (it did not receive the rest): there the checks must say so.

Prints one line per run and a last JSON line; exits 1 if any run broke a rule. ``--quick``:
2 runs. Delays and the order of signals come from ``--seed``.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sm_msgs_py import ros_env  # noqa: E402
from sm_msgs_py.bag import bag_summary  # noqa: E402

NODES = ("recorder", "simulator", "learner", "evaluator", "explorer")


def wait_for(predicate, timeout: float, interval: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def one_run(run_dir: Path, target: str, signum: int, delay: float, timeout: float) -> dict:
    """One launcher run signalled once; returns what was checked and every broken rule."""
    log = run_dir.with_suffix(".log")
    env = ros_env.child_env(None)
    env.pop("ROS_DOMAIN_ID", None)
    cmd = [sys.executable, "-m", "sm_learner.experiment.launch", "--run-dir", str(run_dir), "--status-period", "1",
           "--transitions", "1000000", "--steps", "1000000"]
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=open(log, "wb"), stderr=subprocess.STDOUT,
                         start_new_session=True)
    broken: list[str] = []
    try:
        training = wait_for(lambda: re.search(r"step [1-9]\d*/", log.read_text(errors="replace")) is not None,
                            timeout, 0.2)
        if not training:
            broken.append("the graph never reached training")
        time.sleep(delay)
        if target == "launcher":
            p.send_signal(signum)
        else:
            pid = json.loads((run_dir / "pids.json").read_text())[target]
            os.kill(pid, signum)
            if not wait_for(lambda: not alive(pid) or p.poll() is not None, 60, 0.1):
                broken.append(f"{target} did not stop within 60 s of its signal")
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        rc = p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        rc = None
        broken.append(f"the launcher did not exit within {timeout:.0f} s")
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return {"target": target, "signal": signal.Signals(signum).name, "delay_s": round(delay, 3), "rc": rc,
            **judge(run_dir, log, target, rc, broken)}


def judge(run_dir: Path, log: Path, target: str, rc, broken: list[str]) -> dict:
    """The rules of an orderly stop, checked from the run's own files."""
    want_rc, want_status = (130, "interrupted") if target in ("launcher", "explorer") else (1, "failed")
    if rc != want_rc:
        broken.append(f"exit code {rc}, expected {want_rc}")
    texts = {"launcher": log.read_text(errors="replace")}
    for f in sorted((run_dir / "logs").glob("*.log")):
        texts[f.stem] = f.read_text(errors="replace")
    for name, text in texts.items():
        if "Traceback" in text:
            broken.append(f"Traceback in the {name} log: ...{text[text.index('Traceback'):][:300]}")
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        broken.append(f"no summary.json ({exc})")
        return {"ok": not broken, "broken": broken}
    if summary.get("status") != want_status:
        broken.append(f"status {summary.get('status')!r}, expected {want_status!r}")
    codes = summary.get("exit_codes", {})
    if set(codes) != set(NODES) or any(c != 0 for c in codes.values()):
        broken.append(f"node exit codes {codes}")
    for check, cut_short_by in (("bag_complete", "recorder"), ("transitions_complete", "learner")):
        c = summary.get("checks", {}).get(check, {})
        if target == cut_short_by:       # stopped before the others: honestly incomplete
            if c.get("status") not in ("ok", "failed"):
                broken.append(f"{check}: {c.get('status')!r}, expected a verdict")
        elif c.get("status") != "ok":
            broken.append(f"{check}: {c.get('status')} ({c.get('detail', '')})")
    try:
        info = bag_summary(run_dir)
        if not info["indexed"] or info["damaged"]:
            broken.append(f"bag indexed {info['indexed']}, damaged {info['damaged']}")
    except Exception as exc:  # noqa: BLE001 - an unreadable bag is a broken rule, reported
        broken.append(f"bag unreadable: {exc}")
    return {"ok": not broken, "broken": broken, "step": summary.get("final", {}).get("step")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--quick", action="store_true", help="2 runs (the suite's size)")
    ap.add_argument("--target", default="launcher", help="launcher, a node name, or 'nodes' (each node in turn)")
    ap.add_argument("--signals", default="SIGINT,SIGTERM", help="comma list; runs cycle through them")
    ap.add_argument("--max-delay", type=float, default=3.0, help="random delay after training starts (s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=240.0)
    ap.add_argument("--out", default=None, help="where the runs go (default: a temporary folder)")
    args = ap.parse_args(argv)
    runs = 2 if args.quick else args.runs
    rng = random.Random(args.seed)
    sigs = [getattr(signal, s.strip()) for s in args.signals.split(",") if s.strip()]
    targets = list(NODES) if args.target == "nodes" else [args.target]
    out = Path(args.out or tempfile.mkdtemp(prefix="sm_stress_"))
    out.mkdir(parents=True, exist_ok=True)
    results = []
    t0 = time.monotonic()
    for k in range(runs):
        target, signum = targets[k % len(targets)], sigs[k % len(sigs)]
        r = one_run(out / f"run{k:02d}", target, signum, rng.uniform(0.0, args.max_delay), args.timeout)
        results.append(r)
        print(f"[stress] run {k + 1}/{runs}: {r['signal']} to {target} after {r['delay_s']:.2f} s -> rc {r['rc']}, "
              f"{'ok' if r['ok'] else 'BROKEN: ' + '; '.join(r['broken'])}", flush=True)
    bad = [r for r in results if not r["ok"]]
    print(json.dumps({"runs": runs, "ok": runs - len(bad), "broken": len(bad), "out": str(out),
                      "wall_s": round(time.monotonic() - t0, 1), "failures": bad}), flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
