"""Science check (on the local toy discrete world, and on sm_sim's discrete world when present): exploration with spatiotemporal consistency (MMT) yields a
representation closer to the sensor position than MM, itself closer than MTM.

2 trials per regime (each with its own world and seeds), 6 networks trained
batched; short run with the LR decayed linearly 1e-3 -> 1e-5 over the whole run (holding
1e-5 for half of a short run wastes it: see docs/learner.md, "Training length")."""
import time

import numpy as np
import pytest
import torch

from sm_learner import TrainConfig, Trainer, TransitionData
from sm_learner.toyworld import ToyDiscreteWorld

REGIMES = ("MTM", "MM", "MMT")
WORLD_SEEDS = (0, 2)
STEPS = 4000
N_TRANSITIONS = 100_000


def toy_data():
    data, grids, pos = [], [], []
    for ws in WORLD_SEEDS:
        w = ToyDiscreteWorld(ws)
        g, p = w.probe_grid()
        for i, r in enumerate(REGIMES):
            data.append(w.collect(r, N_TRANSITIONS, seed=100 * ws + i))
            grids.append(g)
            pos.append(p)
    return data, grids, pos


def sim_data():
    sm_sim = pytest.importorskip("sm_sim")
    if not hasattr(sm_sim, "make_world") or not hasattr(sm_sim, "Exploration"):
        pytest.skip("sm_sim does not provide make_world/Exploration yet")
    data, grids, pos = [], [], []
    for ws in (0, 1):
        w = sm_sim.make_world("discrete", ws)
        g, p = w.probe_grid()
        for i, r in enumerate(REGIMES):
            data.append(TransitionData.from_batch(sm_sim.Exploration(w, r, 100 * ws + i).collect(N_TRANSITIONS)))
            grids.append(g)
            pos.append(p)
    return data, grids, pos


@pytest.mark.parametrize("source", ["toyworld", "sm_sim"])
def test_mmt_below_mm_below_mtm(source):
    torch.set_num_threads(1)  # the suite shares 2 cores; one thread avoids OpenMP contention
    data, grids, pos = toy_data() if source == "toyworld" else sim_data()
    cfg = TrainConfig(lr_decay_steps=STEPS, max_steps=STEPS, seed=7)
    tr = Trainer(cfg, 3, 4, members=len(data))
    tr.fit_normalization(data)
    t0 = time.time()
    losses = tr.train(data, STEPS, progress=False)
    q = np.array([d["Q_p"] for d in tr.evaluate(np.stack(grids), np.stack(pos))]).reshape(len(WORLD_SEEDS), 3)
    qm = q.mean(0)
    print(f"\nQ_p per trial (rows) MTM/MM/MMT:\n{q}\nmean {qm}  loss {losses}  {time.time() - t0:.1f}s")
    # fixed behaviour (glorot init, LR decayed over the whole run), sm_sim world:
    # MTM ~0.21, MM ~0.065, MMT ~0.018 (toy: 0.20 / 0.062 / 0.010); LeCun + half-run decay gave
    # MMT ~0.04, which the absolute bound below rejects
    assert qm[2] < 0.5 * qm[1] and qm[1] < 0.5 * qm[0], qm
    assert qm[2] < 0.03, qm  # MMT captures the metric
    assert qm[0] > 0.1  # MTM captures no spatial structure
