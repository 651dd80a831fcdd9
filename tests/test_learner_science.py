"""Science check: exploration with spatiotemporal consistency (MMT) yields a
representation closer to the sensor position than MM, itself closer than MTM.

2 trials per regime (each with its own world and seeds), 6 networks trained
batched; short run with the LR schedule compressed (decay over the first half)."""
import time

import numpy as np
import torch

from sm_learner import TrainConfig, Trainer
from sm_learner.toyworld import ToyDiscreteWorld

REGIMES = ("MTM", "MM", "MMT")
WORLD_SEEDS = (0, 2)
STEPS = 4000
N_TRANSITIONS = 100_000


def test_mmt_below_mm_below_mtm():
    torch.set_num_threads(min(2, torch.get_num_threads()))
    data, grids, pos = [], [], []
    for ws in WORLD_SEEDS:
        w = ToyDiscreteWorld(ws)
        g, p = w.probe_grid()
        for i, r in enumerate(REGIMES):
            data.append(w.collect(r, N_TRANSITIONS, seed=100 * ws + i))
            grids.append(g)
            pos.append(p)
    cfg = TrainConfig(lr_decay_steps=STEPS // 2, max_steps=STEPS, seed=7)
    tr = Trainer(cfg, 3, 4, members=len(data))
    tr.fit_normalization(data)
    t0 = time.time()
    losses = tr.train(data, STEPS, progress=False)
    q = np.array([d["Q_p"] for d in tr.evaluate(np.stack(grids), np.stack(pos))]).reshape(len(WORLD_SEEDS), 3)
    qm = q.mean(0)
    print(f"\nQ_p per trial (rows) MTM/MM/MMT:\n{q}\nmean {qm}  loss {losses}  {time.time() - t0:.1f}s")
    assert qm[2] < qm[1] < qm[0], qm
    assert qm[0] > 0.1  # MTM captures no spatial structure
