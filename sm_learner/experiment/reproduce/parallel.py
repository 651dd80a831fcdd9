"""Parts in child processes (``--jobs N``): each child runs one part with one torch thread in its
own session; the parent starts at most N at a time, forwards a stop, and reads each finished
part's result file (:func:`.part.load_result`), never running it again."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from sm_msgs_py import signals

from .cases import Case, longest_first
from .part import load_result


@dataclass(frozen=True)
class Options:
    """How ``sm-reproduce`` runs (the command line, typed); :meth:`part_command` is a child's line."""
    out: Path = Path("runs/reproduce")
    mode: str = "default"
    seed: int = 0
    trials: int | None = None
    device: str | None = None
    resume: bool = True
    progress: bool = True
    figures: bool = True
    jobs: int = 1
    threads: int = 0
    summary: bool = True
    scale: float = 1.0
    svg: bool = False
    ray: str | None = None
    gpus_per_part: float = 0.0

    def part_command(self, c: Case) -> list[str]:
        """The command line of one part's child process: one part, in that process (``--jobs 1``:
        a child never starts children of its own), one torch thread unless asked otherwise."""
        cmd = [sys.executable, "-m", "sm_learner.experiment.reproduce", "--cases", c.name, "--part", c.tag,
               "--out", str(self.out), "--jobs", "1", "--seed", str(self.seed), "--summary", "none",
               "--threads", str(self.threads or 1)]
        cmd += {"paper": ["--paper"], "quick": ["--quick"]}.get(self.mode, [])
        cmd += (["--trials", str(self.trials)] if self.trials else []) + (["--device", self.device] if self.device else [])
        cmd += ([] if self.resume else ["--fresh"]) + ["--scale", repr(self.scale)]
        return cmd


def default_jobs() -> int:
    """One process per core this process may run on (never oversubscribed: each trains with one thread)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def run_children(units: list[Case], opts: Options) -> None:
    """Run the parts in up to ``opts.jobs`` child processes, the longest first; a failed child fails
    the run, naming its part; a stop request (Ctrl-C) is passed on to the children, which keep their
    checkpoints."""
    # a finished part is not started again (its child took ~25 s to import and find it done)
    todo = [u for u in units if not (opts.resume and load_result(u, opts.out, opts.seed) is not None)]
    pending, running, failed = longest_first(todo), {}, []
    try:
        while pending or running:
            while pending and len(running) < opts.jobs:
                c = pending.pop(0)
                # Its own session: on a shared machine with autogroup scheduling each part then gets
                # a process's share of the CPU, as the ROS nodes that launchers start do.
                with signals.spawn_blocked():    # a stop sent while the part imports waits for its handlers
                    running[f"{c.name}/{c.tag}"] = subprocess.Popen(opts.part_command(c), start_new_session=True)
            time.sleep(0.5)
            signals.raise_if_requested()
            for name, proc in list(running.items()):
                if proc.poll() is not None:
                    del running[name]
                    if proc.returncode != 0:
                        failed.append(f"{name} (exit {proc.returncode})")
                        if proc.returncode == 130:
                            raise signals.Interrupted(f"{name} was interrupted")
    except signals.Interrupted:
        for proc in running.values():        # children have their own sessions: stop them here
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in running.values():
            proc.wait()
        raise
    if failed:
        raise RuntimeError(f"case(s) failed: {', '.join(failed)}")
