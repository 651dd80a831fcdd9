#!/usr/bin/env python
"""Benchmark of the Trainer on this machine: model-steps/s of one plain PyTorch network, of the
Trainer at 10 members (fast path and the autograd path), the FLOP rate against a large sgemm
measured in the same run at the same thread count, and the share of training time the arm's
evaluation (Q_p, Q_h over the 512-state probe grid, every 250 steps) costs.

Figures are interleaved in many short rounds and each reported as the median over the rounds
(and, under ``best``, the fastest round), so that a neighbour's load hits all of them alike;
only ratios within one run mean anything.  The last line of output is one JSON object.

    python scripts/bench_learner.py [--quick] [--rounds 15] [--seconds 0.5] [--threads 1] [--device cpu]

FLOPs are counted per model-step as multiply-adds x 2 of every linear layer: forward, the
weight gradient, and the input gradient for all but each net's first layer (no input
gradient is needed there): 52.6 MFLOP for the discrete world's network (batch 100).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time

import numpy as np
import torch
from torch import nn

from sm_learner import TrainConfig, Trainer, TransitionData, select_device
from sm_learner.model import flops_per_model_step
from sm_learner.toyworld import ToyDiscreteWorld

EVAL_EVERY = 250   # the default reproduction schedule's evaluation period


def timed(fn, seconds: float, sync) -> float:
    """Calls of fn per second over about `seconds` (at least 2 calls)."""
    n, t0 = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        sync()
        dt = time.perf_counter() - t0
        if dt >= seconds and n >= 2:
            return n / dt


def discrete_data(k: int, n: int) -> list[TransitionData]:
    return [ToyDiscreteWorld(i).collect(("MTM", "MM", "MMT")[i % 3], n, seed=i) for i in range(k)]


def arm_like(k: int, n: int, seed: int = 0):
    """Arm-shaped data (3 joint angles, 10 distance-like sensations) and the arm's probe grid
    (8 x 8 x 8 joint angles, planar 3-link tip positions).  Only the shapes matter here."""
    rng = np.random.default_rng(seed)
    proj = rng.normal(size=(5, 10))

    def sense(m):
        a = np.cumsum(m, 1)
        tip = np.stack([np.cos(a).sum(1), np.sin(a).sum(1), np.cos(a[:, 2]), np.sin(a[:, 2]), a[:, 0]], 1)
        return np.tanh(tip @ proj).astype(np.float32)

    data = []
    for _ in range(k):
        m = rng.uniform(-math.pi, math.pi, size=(n, 3)).astype(np.float32)
        m1 = rng.uniform(-math.pi, math.pi, size=(n, 3)).astype(np.float32)
        data.append(TransitionData(m, sense(m), m1, sense(m1)))
    g = -math.pi + 2 * math.pi * np.arange(8) / 8
    grid = np.stack([x.ravel() for x in np.meshgrid(g, g, g, indexing="ij")], 1)
    a = np.cumsum(grid, 1)
    pos = np.stack([np.cos(a).sum(1), np.sin(a).sum(1)], 1)
    return data, np.stack([grid] * k), np.stack([pos] * k)


def plain_network(device, data: TransitionData, batch: int = 100):
    """What a user writes: one nn.Sequential siamese network, torch.optim.Adam, loss.item()."""
    torch.manual_seed(0)
    enc = nn.Sequential(nn.Linear(3, 150), nn.SELU(), nn.Linear(150, 100), nn.SELU(),
                        nn.Linear(100, 50), nn.SELU(), nn.Linear(50, 3)).to(device)
    pred = nn.Sequential(nn.Linear(10, 200), nn.SELU(), nn.Linear(200, 150), nn.SELU(),
                         nn.Linear(150, 100), nn.SELU(), nn.Linear(100, 4)).to(device)
    opt = torch.optim.Adam(list(enc.parameters()) + list(pred.parameters()), lr=1e-3)
    arrs = []
    for a in data.arrays():  # pre-normalised on the device (favours the baseline)
        lo, hi = a.min(0), a.max(0)
        sc = np.where(hi > lo, 1.6 / np.where(hi > lo, hi - lo, 1), 0)
        arrs.append(torch.tensor((a - (lo + hi) / 2) * sc, dtype=torch.float32, device=device))
    m_t, s_t, m_t1, s_t1 = arrs
    rng = np.random.default_rng(0)

    def step():
        idx = torch.from_numpy(rng.integers(0, m_t.shape[0], batch)).to(device)
        h_t, h_t1 = enc(m_t[idx]), enc(m_t1[idx])
        out = pred(torch.cat([h_t, h_t1, s_t[idx]], 1))
        loss = (out - s_t1[idx]).pow(2).sum(1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        loss.item()
    return step


def make_trainer(data, device, step_impl="auto", sensation_dim=4):
    k = len(data)
    tr = Trainer(TrainConfig(), 3, sensation_dim, members=k, seeds=list(range(k)), device=device,
                 step_impl=step_impl, threads=torch.get_num_threads())
    tr.fit_normalization(data)
    tr.train(data, 3, progress=False)
    return tr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--seconds", type=float, default=0.5, help="time per figure per round")
    ap.add_argument("--transitions", type=int, default=20_000)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1: one per process)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--chunk", type=int, default=50,
                    help="steps per Trainer.train() call (each call loads the datasets once)")
    ap.add_argument("--quick", action="store_true", help="8 rounds of 0.2 s per figure (~20 s in all)")
    a = ap.parse_args()
    if a.quick:
        a.rounds, a.seconds, a.transitions, a.chunk = 8, 0.2, 5000, 20
    torch.set_num_threads(a.threads)
    dev = select_device(a.device)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    name = torch.cuda.get_device_name(dev) if dev.type == "cuda" else platform.processor() or platform.machine()
    load0 = os.getloadavg()
    print(f"machine: {os.cpu_count()} CPU cores, torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"device {dev} ({name}), load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")

    data10 = discrete_data(10, a.transitions)
    arm_data, arm_grid, arm_pos = arm_like(10, a.transitions)
    plain = plain_network(dev, data10[2])
    fast10 = make_trainer(data10, dev)
    auto10 = make_trainer(data10, dev, "autograd")
    arm10 = make_trainer(arm_data, dev, sensation_dim=10)
    A, B = torch.randn(2048, 2048, device=dev), torch.randn(2048, 2048, device=dev)
    figs = {k: [] for k in ("plain", "fast10", "auto10", "arm10", "sgemm", "eval")}
    for r in range(a.rounds):
        figs["plain"].append(timed(plain, a.seconds, sync))
        figs["fast10"].append(10 * a.chunk * timed(lambda: fast10.train(data10, a.chunk, progress=False), a.seconds, sync))
        figs["auto10"].append(10 * a.chunk * timed(lambda: auto10.train(data10, a.chunk, progress=False), a.seconds, sync))
        figs["arm10"].append(10 * a.chunk * timed(lambda: arm10.train(arm_data, a.chunk, progress=False), a.seconds, sync))
        figs["sgemm"].append(timed(lambda: A @ B, a.seconds, sync) * 2 * 2048 ** 3 / 1e9)
        figs["eval"].append(1.0 / timed(lambda: arm10.evaluate(arm_grid, arm_pos), a.seconds / 2, sync))
        if a.rounds <= 8 or (r + 1) % 5 == 0 or r + 1 == a.rounds:
            print(f"round {r + 1}/{a.rounds}: plain {figs['plain'][-1]:.0f}, trainer10 {figs['fast10'][-1]:.0f} "
                  f"(autograd {figs['auto10'][-1]:.0f}), arm trainer10 {figs['arm10'][-1]:.0f} model-steps/s; "
                  f"sgemm {figs['sgemm'][-1]:.1f} GFLOP/s; arm eval {figs['eval'][-1] * 1e3:.1f} ms", flush=True)
    med = {k: statistics.median(v) for k, v in figs.items()}
    best = {k: (min(v) if k == "eval" else max(v)) for k, v in figs.items()}
    # the metrics' previous full-matrix formulation, for the record (one call)
    from sm_learner.metrics import affine_projection, pairwise_distances
    h = arm10.encode(arm_grid)
    t0 = time.perf_counter()
    for k in range(10):
        for src, tgt in ((h[k], arm_pos[k]), (arm_pos[k], h[k])):
            d_t = pairwise_distances(tgt)
            np.abs(pairwise_distances(affine_projection(src, tgt)) - d_t).mean() / d_t.max()
    eval_ref_s = time.perf_counter() - t0
    flops = flops_per_model_step(3, 4)
    flops_arm = flops_per_model_step(3, 10)
    arm_train_s = EVAL_EVERY * 10 / med["arm10"]       # 250 steps of 10 members
    load1 = os.getloadavg()
    res = {
        "plain_model_steps_s": round(med["plain"], 1),
        "trainer10_model_steps_s": round(med["fast10"], 1),
        "trainer10_autograd_model_steps_s": round(med["auto10"], 1),
        "speedup_vs_plain": round(med["fast10"] / med["plain"], 2),
        "speedup_vs_autograd_trainer": round(med["fast10"] / med["auto10"], 2),
        "sgemm_gflops": round(med["sgemm"], 1),
        "trainer10_gflops": round(med["fast10"] * flops / 1e9, 1),
        "sgemm_fraction": round(med["fast10"] * flops / 1e9 / med["sgemm"], 3),
        "plain_sgemm_fraction": round(med["plain"] * flops / 1e9 / med["sgemm"], 3),
        "flops_per_model_step": flops,
        "arm_trainer10_model_steps_s": round(med["arm10"], 1),
        "arm_sgemm_fraction": round(med["arm10"] * flops_arm / 1e9 / med["sgemm"], 3),
        "eval_arm_ms": round(med["eval"] * 1e3, 2),
        "eval_fraction_arm": round(med["eval"] / (arm_train_s + med["eval"]), 4),
        "eval_fraction_arm_full_matrix": round(eval_ref_s / (arm_train_s + eval_ref_s), 4),
        "eval_every": EVAL_EVERY, "arm_probe_states": int(arm_grid.shape[1]),
        "best": {"plain_model_steps_s": round(best["plain"], 1), "trainer10_model_steps_s": round(best["fast10"], 1),
                 "trainer10_autograd_model_steps_s": round(best["auto10"], 1),
                 "sgemm_gflops": round(best["sgemm"], 1),
                 "speedup_vs_plain": round(best["fast10"] / best["plain"], 2),
                 "sgemm_fraction": round(best["fast10"] * flops / 1e9 / best["sgemm"], 3)},
        "step_path": fast10.step_path, "threads": torch.get_num_threads(), "device": str(dev),
        "rounds": a.rounds, "seconds_per_figure": a.seconds, "steps_per_train_call": a.chunk,
        "transitions": a.transitions, "quick": bool(a.quick),
        "loadavg_start": [round(x, 2) for x in load0], "loadavg_end": [round(x, 2) for x in load1],
    }
    print(f"Trainer (10 members): {res['trainer10_model_steps_s']:.0f} model-steps/s = "
          f"{res['speedup_vs_plain']:.2f}x one plain network, {res['sgemm_fraction']:.0%} of sgemm "
          f"({res['sgemm_gflops']:.0f} GFLOP/s); arm evaluation {res['eval_fraction_arm']:.2%} of training "
          f"(full-matrix formula: {res['eval_fraction_arm_full_matrix']:.1%})")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
