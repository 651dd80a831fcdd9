"""Small self-contained discrete-world data generator (paper Appendix A) for
tests and benchmarks of the learning core without sm_sim.

10 x 10 torus, 4 channels = random cubic polynomials of (x/10, y/10),
standardised; window 5 x 5; m = [m1, m2, m3] with m1, m2 in {0, 1, 4, 9, 16}
(p = [sqrt(m1), sqrt(m2)]) and m3 in {0..4} redundant.  Translations are
integer offsets uniform over the torus.  Regimes:
MTM: new translation between t and t+1; MM: never translates;
MMT: new translation every 100 transitions (shared by t and t+1).
"""
from __future__ import annotations

import numpy as np

from .data import TransitionData

GRID, WINDOW, CHANNELS, DEGREE = 10, 5, 4, 3


class ToyDiscreteWorld:
    def __init__(self, seed: int = 0):
        rng = np.random.default_rng(seed)
        xs, ys = np.meshgrid(np.arange(GRID) / GRID, np.arange(GRID) / GRID, indexing="ij")
        exps = [(i, j) for i in range(DEGREE + 1) for j in range(DEGREE + 1 - i)]
        coef = rng.standard_normal((CHANNELS, len(exps)))
        mono = np.stack([xs ** i * ys ** j for i, j in exps], -1)
        table = mono @ coef.T
        table = (table - table.mean((0, 1))) / table.std((0, 1))
        self.table = table.astype(np.float32)
        self.motor_dim, self.sensation_dim = 3, CHANNELS

    @staticmethod
    def position(m):
        return np.rint(np.sqrt(np.asarray(m)[..., :2])).astype(np.int64)

    def sense(self, m, trans):
        p = (self.position(m) + trans) % GRID
        return self.table[p[:, 0], p[:, 1]]

    def sample_motor(self, rng, n):
        lv = rng.integers(0, WINDOW, size=(n, 3))
        m = lv.astype(np.float32)
        m[:, :2] = m[:, :2] ** 2
        return m

    def probe_grid(self):
        lv = np.stack(np.meshgrid(*[np.arange(WINDOW)] * 3, indexing="ij"), -1).reshape(-1, 3)
        m = lv.astype(np.float32)
        m[:, :2] = m[:, :2] ** 2
        return m, lv[:, :2].astype(np.float64)

    def collect(self, regime: str, n: int, seed: int = 0) -> TransitionData:
        rng = np.random.default_rng(seed)
        m_t, m_t1 = self.sample_motor(rng, n), self.sample_motor(rng, n)
        if regime == "MM":
            t0 = t1 = np.zeros((n, 2), np.int64)
        elif regime == "MTM":
            t0 = rng.integers(0, GRID, size=(n, 2))
            t1 = rng.integers(0, GRID, size=(n, 2))
        elif regime == "MMT":
            t0 = t1 = np.repeat(rng.integers(0, GRID, size=((n + 99) // 100, 2)), 100, axis=0)[:n]
        else:
            raise ValueError(f"unknown regime {regime!r}")
        return TransitionData(m_t, self.sense(m_t, t0), m_t1, self.sense(m_t1, t1))
