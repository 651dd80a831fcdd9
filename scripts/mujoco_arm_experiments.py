#!/usr/bin/env python3
"""MTM / MM / MMT on the mujoco_arm world, every member in one batched Trainer (the figures in
docs/sim.md, until sm-reproduce has mujoco_arm cases).

    python scripts/mujoco_arm_experiments.py                 # 10 trials, 3000 steps, 100k transitions, dim_H 3
    python scripts/mujoco_arm_experiments.py --dim-h 8
    python scripts/mujoco_arm_experiments.py --quick         # 2 trials, 300 steps, 5k transitions (smoke)

Trial k uses world seed k and exploration seed k (the reproduction's convention); prints Q_p per
regime (mean, std, trials), the discarded fraction and the one-sided Mann-Whitney U p-values of
Q_p(MM) < Q_p(MTM) and Q_p(MMT) < Q_p(MM).
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from scipy.stats import mannwhitneyu

from sm_learner import TrainConfig, Trainer, TransitionData
from sm_sim import Exploration, make_world

REGIMES = ("MTM", "MM", "MMT")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--transitions", type=int, default=None)
    ap.add_argument("--dim-h", type=int, default=3)
    ap.add_argument("--ray-frame", default="base", choices=("base", "tip"))
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    trials = args.trials or (2 if args.quick else 10)
    steps = args.steps or (300 if args.quick else 3000)
    n = args.transitions or (5000 if args.quick else 100_000)
    torch.set_num_threads(1)
    t0 = time.time()
    data, grids, pos, disc = [], [], [], []
    for k in range(trials):
        w = make_world("mujoco_arm", k, ray_frame=args.ray_frame)
        g, p = w.probe_grid()
        for r in REGIMES:
            b = Exploration(w, r, k).collect(n)
            data.append(TransitionData.from_batch(b))
            grids.append(g)
            pos.append(p)
            disc.append(b.discarded / max(b.attempted, 1))
    t1 = time.time()
    tr = Trainer(TrainConfig(max_steps=steps, lr_decay_steps=steps, dim_h=args.dim_h, eval_every=steps),
                 data[0].motor_dim, data[0].sensation_dim, members=len(data), seeds=list(range(len(data))))
    tr.fit_normalization(data)
    tr.train(data, steps, progress=False)
    q = np.array([e["Q_p"] for e in tr.evaluate(np.stack(grids), np.stack(pos))]).reshape(trials, len(REGIMES))
    print(f"mujoco_arm (rays {args.ray_frame}), dim_H {args.dim_h}, {trials} trials, {steps} steps, {n} transitions: "
          f"collect {t1 - t0:.0f} s, train {time.time() - t1:.0f} s")
    for i, r in enumerate(REGIMES):
        print(f"{r:4s} Q_p {q[:, i].mean():.4f} ± {q[:, i].std():.4f}  discarded {np.mean(disc[i::3]):.0%}  "
              f"trials {np.round(q[:, i], 4).tolist()}")
    for a, b in (("MM", "MTM"), ("MMT", "MM")):
        pv = mannwhitneyu(q[:, REGIMES.index(a)], q[:, REGIMES.index(b)], alternative="less").pvalue
        print(f"Q_p({a}) < Q_p({b}): Mann-Whitney U p = {pv:.2g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
