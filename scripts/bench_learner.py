#!/usr/bin/env python
"""Benchmark: model-steps/s of one network, of K networks batched in one
Trainer (members=K), and of a plain per-network PyTorch loop over K ordinary
nn.Sequential siamese models with their own torch.optim.Adam (what a user
would write).  All measured in the same run on the same device.

    python scripts/bench_learner.py [--members 30] [--steps 200] [--quick] [--threads N] [--device cpu|cuda]
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import torch
from torch import nn

from sm_learner import TrainConfig, Trainer, select_device
from sm_learner.toyworld import ToyDiscreteWorld


def make_data(k, n):
    out = []
    for i in range(k):
        w = ToyDiscreteWorld(i)
        out.append(w.collect(("MTM", "MM", "MMT")[i % 3], n, seed=i))
    return out


def bench_trainer(data, steps, warmup, device):
    k = len(data)
    tr = Trainer(TrainConfig(), 3, 4, members=k, seeds=list(range(k)), device=device)
    tr.fit_normalization(data)
    tr.train(data, warmup, progress=False)
    if device.type == "cuda":
        torch.cuda.synchronize()
    t = time.perf_counter()
    tr.train(data, steps, progress=False)
    if device.type == "cuda":
        torch.cuda.synchronize()
    return k * steps / (time.perf_counter() - t)


def plain_model():
    enc = nn.Sequential(nn.Linear(3, 150), nn.SELU(), nn.Linear(150, 100), nn.SELU(),
                        nn.Linear(100, 50), nn.SELU(), nn.Linear(50, 3))
    pred = nn.Sequential(nn.Linear(10, 200), nn.SELU(), nn.Linear(200, 150), nn.SELU(),
                         nn.Linear(150, 100), nn.SELU(), nn.Linear(100, 4))
    return enc, pred


def bench_loop(data, steps, warmup, device, batch=100):
    models = []
    for i, d in enumerate(data):
        torch.manual_seed(i)
        enc, pred = plain_model()
        enc, pred = enc.to(device), pred.to(device)
        opt = torch.optim.Adam(list(enc.parameters()) + list(pred.parameters()), lr=1e-3)
        # data pre-normalised on the device (favours the baseline)
        arrs = []
        for a in d.arrays():
            lo, hi = a.min(0), a.max(0)
            sc = np.where(hi > lo, 1.6 / np.where(hi > lo, hi - lo, 1), 0)
            arrs.append(torch.tensor((a - (lo + hi) / 2) * sc, dtype=torch.float32, device=device))
        models.append((enc, pred, opt, arrs, np.random.default_rng(i)))

    def one_round():
        for enc, pred, opt, (m_t, s_t, m_t1, s_t1), rng in models:
            idx = torch.from_numpy(rng.integers(0, m_t.shape[0], batch)).to(device)
            h_t, h_t1 = enc(m_t[idx]), enc(m_t1[idx])
            out = pred(torch.cat([h_t, h_t1, s_t[idx]], 1))
            loss = (out - s_t1[idx]).pow(2).sum(1).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            loss.item()  # a user logs / checks the loss each step

    for _ in range(warmup):
        one_round()
    if device.type == "cuda":
        torch.cuda.synchronize()
    t = time.perf_counter()
    for _ in range(steps):
        one_round()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return len(models) * steps / (time.perf_counter() - t)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=30)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--transitions", type=int, default=20_000)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: all CPU cores)")
    ap.add_argument("--device", default=None)
    ap.add_argument("--quick", action="store_true", help="smoke test: 4 members, 10 steps")
    a = ap.parse_args()
    if a.quick:
        a.members, a.steps, a.transitions = 4, 10, 2000
    torch.set_num_threads(a.threads or os.cpu_count() or 1)
    dev = select_device(a.device)
    warm = max(2, a.steps // 10)
    name = torch.cuda.get_device_name(dev) if dev.type == "cuda" else platform.processor() or platform.machine()
    print(f"machine: {os.cpu_count()} CPU cores, torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"device {dev} ({name})")
    data = make_data(a.members, a.transitions)
    solo = bench_trainer(data[:1], a.steps * 2, warm, dev)
    print(f"one network (Trainer, members=1):        {solo:9.1f} model-steps/s")
    batched = bench_trainer(data, a.steps, warm, dev)
    print(f"{a.members} networks batched (members={a.members}):   {batched:9.1f} model-steps/s")
    loop = bench_loop(data, max(a.steps // 2, 2), warm, dev)
    print(f"{a.members} networks, plain nn.Sequential loop: {loop:9.1f} model-steps/s")
    print(f"ratio batched / plain loop: {batched / loop:.2f}x   (batched / one network: {batched / solo:.2f}x)")


if __name__ == "__main__":
    main()
