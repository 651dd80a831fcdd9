"""Per-component affine normalisation to [-0.8, 0.8] (paper, Appendix A).

``y = (x - centre) * scale`` with ``centre = (min + max) / 2`` and
``scale = 1.6 / (max - min)``; a constant component (span 0) gets scale 0, so it
maps to 0 without a division by zero.  The motor normaliser is fitted on m_t and
m_t1 together, the sensation normaliser on s_t and s_t1 together.  An online
learner fits it once on a warm-up sample and then keeps it fixed (values
outside the warm-up range simply map outside [-0.8, 0.8]).
"""
from __future__ import annotations

import numpy as np

SPAN = 0.8


class Normalizer:
    def __init__(self, centre, scale):
        self.centre = np.asarray(centre, dtype=np.float64).reshape(-1)
        self.scale = np.asarray(scale, dtype=np.float64).reshape(-1)
        if self.centre.shape != self.scale.shape:
            raise ValueError("centre and scale must have the same size")

    @property
    def dim(self) -> int:
        return self.centre.size

    @classmethod
    def fit(cls, array, span: float = SPAN) -> "Normalizer":
        a = np.asarray(array, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] == 0:
            raise ValueError(f"Normalizer.fit needs a non-empty (N, d) array, got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("Normalizer.fit: array has non-finite values")
        lo, hi = a.min(axis=0), a.max(axis=0)
        width = hi - lo
        scale = np.zeros_like(width)
        nz = width > 0
        scale[nz] = 2.0 * span / width[nz]
        return cls((lo + hi) / 2.0, scale)

    def apply(self, x) -> np.ndarray:
        x = np.asarray(x)
        return ((x - self.centre) * self.scale).astype(np.float32)

    def inverse(self, y) -> np.ndarray:
        """Inverse on non-constant components (constant ones return the centre)."""
        y = np.asarray(y, dtype=np.float64)
        safe = np.where(self.scale > 0, self.scale, 1.0)
        return np.where(self.scale > 0, y / safe, 0.0) + self.centre

    def state_dict(self) -> dict:
        return {"centre": self.centre.tolist(), "scale": self.scale.tolist()}

    @classmethod
    def from_state(cls, state: dict) -> "Normalizer":
        return cls(state["centre"], state["scale"])

    def __eq__(self, other) -> bool:
        return isinstance(other, Normalizer) and np.array_equal(self.centre, other.centre) \
            and np.array_equal(self.scale, other.scale)

    def __repr__(self) -> str:
        return f"Normalizer(dim={self.dim})"
