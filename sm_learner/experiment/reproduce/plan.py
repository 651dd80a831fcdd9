"""``sm-reproduce --plan``: what the chosen cases will cost on this machine, before any of them runs.

Why: the default grid is about an hour of a 2-core machine and the ablations more than twice that;
a user should know which before starting one, and a time target (issue 24) needs the floor that the
hardware sets, not a hope. Nothing is collected or trained for real: the plan measures this
machine's training rate (model-steps per second, one torch thread, as each part trains) for each
network the parts train, on random data for about a second each, and its float32 matrix-product
rate (one large sgemm, the most any trainer could reach here), then packs the parts still to run
onto ``--jobs`` workers, the longest first, as the run does (:func:`.cases.longest_first`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from sm_msgs_py import signals

from ...data import TransitionData
from ...model import flops_per_model_step
from ...trainer import TrainConfig, Trainer
from .cases import Case, longest_first
from .part import fmt_s, load_result

RATE_TRANSITIONS = 2_000        # per member: enough to draw batches from; the rate does not depend on it
ROUNDS = 3


@dataclass(frozen=True)
class PartCost:
    """One part's training work and what it takes here."""
    part: Case
    motor_dim: int
    sensation_dim: int
    model_steps: int             # steps x trials (one network per trial)
    flops: float
    rate: float                  # model-steps per second measured here for this network
    done: bool                   # finished in --out already: kept, not run again

    @property
    def seconds(self) -> float:
        return 0.0 if self.done else self.model_steps / self.rate


@dataclass(frozen=True)
class Plan:
    parts: list[PartCost]
    jobs: int
    sgemm_gflops: float          # one core, float32
    device: str

    @property
    def todo(self) -> list[PartCost]:
        return [p for p in self.parts if not p.done]

    @property
    def wall_s(self) -> float:
        """Training wall time of the parts still to run, packed as the run packs them."""
        return makespan([p.seconds for p in self.todo], self.jobs)

    @property
    def floor_s(self) -> float:
        """Their floating-point work at the matrix-product rate on every worker: no trainer beats it here."""
        return sum(p.flops for p in self.todo) / (self.sgemm_gflops * 1e9 * self.jobs)


def makespan(seconds: list[float], jobs: int) -> float:
    """The wall time of tasks taken in the order given, each by the first worker to be free."""
    free = [0.0] * max(1, int(jobs))
    for s in seconds:
        i = free.index(min(free))
        free[i] += s
    return max(free)


def measure_rate(motor_dim: int, sensation_dim: int, dim_h: int, members: int, activation: str,
                 init: str | None, seconds: float = 1.0, device=None) -> float:
    """Model-steps per second of a ``members``-network Trainer here (one thread, as a part trains)."""
    rng = np.random.default_rng(0)
    n = RATE_TRANSITIONS
    data = [TransitionData(*(rng.normal(size=(n, d)).astype(np.float32)
                             for d in (motor_dim, sensation_dim, motor_dim, sensation_dim)))
            for _ in range(members)]
    config = TrainConfig(dim_h=dim_h, activation=activation, init=init, max_steps=10**9, lr_decay_steps=10**6,
                         eval_every=10**9, status_every=10**9)
    trainer = Trainer(config, motor_dim, sensation_dim, members=members, device=device, threads=1)
    trainer.fit_normalization(np.concatenate([d.m_t for d in data]), np.concatenate([d.s_t for d in data]))
    trainer.train(data, 10, progress=False)                    # warm-up: buffers, kernels
    rounds = []
    for _ in range(ROUNDS):     # the median of short rounds: a shared VM's stolen moments hit one, not all
        steps, t0 = 0, time.perf_counter()
        while steps < 20 or time.perf_counter() - t0 < seconds / ROUNDS:
            signals.raise_if_requested()             # Ctrl-C: between two calls
            trainer.train(data, 10, progress=False)
            steps += 10
        rounds.append(members * steps / (time.perf_counter() - t0))
    return float(np.median(rounds))


def sgemm_gflops(seconds: float = 0.5) -> float:
    """float32 GFLOP/s of one 1024^3 matrix product on one thread (the best case of any layer)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        a, b = torch.randn(1024, 1024), torch.randn(1024, 1024)
        a @ b
        n, t0 = 0, time.perf_counter()
        while n < 2 or time.perf_counter() - t0 < seconds:
            a @ b
            n += 1
        return 2 * 1024 ** 3 * n / (time.perf_counter() - t0) / 1e9
    finally:
        torch.set_num_threads(threads)


def plan(cases: list[Case], out: Path, seed: int, jobs: int, device=None, seconds: float = 1.0,
         resume: bool = True) -> Plan:
    """Every part of ``cases`` with its work and its measured rate (one measurement per network)."""
    rates: dict[tuple, float] = {}
    parts = []
    for u in longest_first([u for c in cases for u in c.parts()]):
        world = u.make_world(seed)
        dims = (world.n_motors, world.sensation_size)
        key = (*dims, u.dim_h, u.trials, u.activation, u.init)
        if key not in rates:
            rates[key] = measure_rate(*dims, u.dim_h, u.trials, u.activation, u.init, seconds, device)
        done = resume and load_result(u, out, seed) is not None
        parts.append(PartCost(u, *dims, u.steps * u.trials, u.steps * u.trials * flops_per_model_step(*dims, u.dim_h),
                              rates[key], done))
    return Plan(parts, jobs, sgemm_gflops(min(seconds, 0.5)), str(device or "cpu"))


def plan_text(p: Plan, mode: str) -> str:
    """The plan as the user reads it: a table of the parts, then the totals, the wall time and the floor."""
    lines = [f"Plan of the {mode} schedule on this machine ({p.device}, {p.jobs} part(s) at a time, one torch "
             f"thread each); float32 matrix products here: {p.sgemm_gflops:.0f} GFLOP/s a core.", "",
             "| part | trials | steps | model-steps | TFLOP | model-steps/s here | training |",
             "|---|---|---|---|---|---|---|"]
    for c in p.parts:
        took = "done, kept" if c.done else fmt_s(c.seconds)
        lines.append(f"| {c.part.name}/{c.part.tag} | {c.part.trials} | {c.part.steps:,} | {c.model_steps:,} | "
                     f"{c.flops / 1e12:.3g} | {c.rate:.0f} | {took} |")
    todo = p.todo
    work, flops = sum(c.model_steps for c in todo), sum(c.flops for c in todo)
    lines += ["", f"To run: {len(todo)} of {len(p.parts)} parts, {work / 1e6:.3g} M model-steps, {flops / 1e12:.3g} TFLOP."]
    if todo:
        cpu = sum(c.seconds for c in todo)
        lines += [f"Training: {fmt_s(cpu)} of CPU; on {p.jobs} worker(s), the longest part first: about "
                  f"{fmt_s(p.wall_s)} of wall time (collection and evaluation add a few per cent; parts side "
                  f"by side may slow each other).",
                  f"Floor: the same work at the matrix-product rate on every worker takes {fmt_s(p.floor_s)}; "
                  f"the trainer reaches {100 * flops / cpu / (p.sgemm_gflops * 1e9):.0f} % of that rate here."]
    return "\n".join(lines)
