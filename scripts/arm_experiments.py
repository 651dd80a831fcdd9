#!/usr/bin/env python3
"""The controlled experiments behind the arm's world defaults (docs/reproduction.md).

    python scripts/arm_experiments.py baseline   # E1: MTM/MM/MMT, 4 seeds, 6k steps, rooms before the fix
    python scripts/arm_experiments.py clutter    # E2: MM in the rooms before, with a clear reach disk, empty
    python scripts/arm_experiments.py init       # E3: E2's rooms with PyTorch's default init
    python scripts/arm_experiments.py diag       # data only: reach disk covered, affine R^2 of MM sensations
    ... --quick                                  # tiny sizes (smoke test)

Each experiment changes one thing against the same seeds; every member of an experiment trains
in one batched Trainer. Prints Q_p (full probe grid), Q_p on the bin-centred grid (no folded
arm), Q_p on the probe states MM visits, Q_h, the final loss and the discarded fraction.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from collections import defaultdict

import numpy as np
import torch

from sm_learner import TrainConfig, Trainer, TransitionData, dissimilarities
from sm_sim import Exploration, make_world

BEFORE = {"clear_reach": False}          # the rooms before the fix: objects may lie on the arm


def bin_centred_grid(world):
    k = -math.pi + 2 * math.pi * (np.arange(8) + 0.5) / 8
    m = np.stack([g.ravel() for g in np.meshgrid(k, k, k, indexing="ij")], 1)
    return m, world.sensor_position(m)


def run(members, steps, transitions, init=None):
    """members: (label, regime, seed, world params) -> one row of results per member."""
    t0 = time.time()
    data, grids, pos, alt, vis, disc = [], [], [], [], [], []
    for _, regime, seed, params in members:
        w = make_world("arm", seed, **params)
        b = Exploration(w, regime, seed).collect(transitions)
        data.append(TransitionData.from_batch(b))
        disc.append(b.discarded / max(b.attempted, 1))
        g, p = w.probe_grid()
        grids.append(g)
        pos.append(p)
        alt.append(bin_centred_grid(w))
        vis.append(w.sense(g, np.zeros((len(g), 2)))[1] if regime == "MM" else np.ones(len(g), bool))
    cfg = TrainConfig(max_steps=steps, lr_decay_steps=steps, init=init, eval_every=steps)
    tr = Trainer(cfg, data[0].motor_dim, data[0].sensation_dim, members=len(members), seeds=[m[2] for m in members])
    tr.fit_normalization(data)
    tr.train(data, n_steps=steps, progress=False)
    h = tr.encode(np.stack(grids))
    h_alt = tr.encode(np.stack([a[0] for a in alt]))
    rows = []
    for i, (label, regime, seed, _) in enumerate(members):
        q = dissimilarities(h[i], pos[i])
        rows.append({"label": label, "regime": regime, "Q_p": q["Q_p"], "Q_h": q["Q_h"],
                     "Q_p_bin_centred": dissimilarities(h_alt[i], alt[i][1])["Q_p"],
                     "Q_p_visited": dissimilarities(h[i][vis[i]], pos[i][vis[i]])["Q_p"],
                     "loss": float(tr.last_loss[i]), "discarded": disc[i]})
    print(f"({len(members)} networks, {steps} steps, {transitions} transitions: {time.time() - t0:.0f} s)")
    return rows


def report(rows, title):
    groups = defaultdict(list)
    for r in rows:
        groups[(r["label"], r["regime"])].append(r)
    print(f"\n{title}\n| room | regime | Q_p | Q_p bin-centred | Q_p visited | Q_h | loss | discarded |")
    print("|---|---|---|---|---|---|---|---|")
    for (label, regime), rs in groups.items():
        def mean(k):
            return np.mean([r[k] for r in rs])
        qp = np.array([r["Q_p"] for r in rs])
        print(f"| {label} | {regime} | {qp.mean():.4f} ± {qp.std():.4f} | {mean('Q_p_bin_centred'):.4f} | "
              f"{mean('Q_p_visited'):.4f} | {mean('Q_h'):.4f} | {mean('loss'):.3g} | {mean('discarded'):.0%} |")
    sys.stdout.flush()


def diag(n_seeds: int, n: int) -> None:
    rng = np.random.default_rng(0)
    print("| room | reach disk covered by objects | affine R^2 of the MM sensation on p |\n|---|---|---|")
    for label, params in (("before (objects anywhere)", BEFORE), ("clear reach disk (default)", {})):
        cov, r2 = [], []
        for seed in range(n_seeds):
            w = make_world("arm", seed, **params)
            m = w.sample_motor(rng, n)
            s, v = w.sense(m, np.zeros((n, 2)))
            p, s = w.sensor_position(m)[v], s[v]
            x = np.hstack([p, np.ones((len(p), 1))])
            res = s - x @ np.linalg.lstsq(x, s, rcond=None)[0]
            r2.append(1 - res.var(0).sum() / s.var(0).sum())
            a, rad = rng.random(n) * 2 * np.pi, w.reach * np.sqrt(rng.random(n))
            cov.append(1 - w.is_free(np.stack([rad * np.cos(a), rad * np.sin(a)], 1)).mean())
        print(f"| {label} | {np.round(cov, 3).tolist()} | {np.mean(r2):.2f} ({min(r2):.2f} to {max(r2):.2f}) |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiment", choices=("baseline", "clutter", "init", "diag"))
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    q = args.quick
    if args.experiment == "diag":
        diag(2 if q else 6, 2000 if q else 20000)
        return 0
    seeds = range(2 if q else (4 if args.experiment == "baseline" else 3))
    if args.experiment == "baseline":
        members = [("before", r, s, BEFORE) for r in ("MTM", "MM", "MMT") for s in seeds]
        report(run(members, 100 if q else 6000, 3000 if q else 200_000), "E1 baseline")
        return 0
    rooms = {"before": BEFORE, "clear reach disk": {}, "empty": {"n_objects": (0, 0)}}
    if args.experiment == "init":
        rooms.pop("empty")
    members = [(label, "MM", s, params) for label, params in rooms.items() for s in seeds]
    init = "torch" if args.experiment == "init" else None
    report(run(members, 100 if q else 4000, 3000 if q else 100_000, init=init), f"{args.experiment} (init {init or 'glorot'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
