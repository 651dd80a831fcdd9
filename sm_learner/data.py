"""Transition datasets: validated fixed arrays and a bounded replay buffer.

Both expose ``len(source)`` and ``take(idx) -> (m_t, s_t, m_t1, s_t1)`` so the
trainer samples them through one code path (indices drawn by the trainer's
per-member generator, uniform over the current contents).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import LearnerDataError

FIELDS = ("m_t", "s_t", "m_t1", "s_t1")


def _as_2d(name, a):
    try:
        a = np.asarray(a, dtype=np.float32)
    except (TypeError, ValueError) as exc:
        raise LearnerDataError(f"{name} cannot be converted to float32: {exc}") from None
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise LearnerDataError(f"{name} must be 2-D (N, dim), got shape {a.shape}")
    return a


def check_finite(name, a):
    bad = ~np.isfinite(a)
    if bad.any():
        rows = np.flatnonzero(bad.any(axis=1))
        raise LearnerDataError(
            f"{name} has {int(bad.sum())} non-finite values (first at row {int(rows[0])})")


def validate_arrays(m_t, s_t, m_t1, s_t1, motor_dim=None, sensation_dim=None, allow_empty=False):
    arrs = [_as_2d(n, a) for n, a in zip(FIELDS, (m_t, s_t, m_t1, s_t1))]
    n = arrs[0].shape[0]
    for name, a in zip(FIELDS, arrs):
        if a.shape[0] != n:
            raise LearnerDataError(f"{name} has {a.shape[0]} rows but m_t has {n}")
    if n == 0 and not allow_empty:
        raise LearnerDataError("dataset is empty (0 transitions)")
    md = motor_dim if motor_dim is not None else arrs[0].shape[1]
    sd = sensation_dim if sensation_dim is not None else arrs[1].shape[1]
    for name, a, want in zip(FIELDS, arrs, (md, sd, md, sd)):
        if a.shape[1] != want:
            raise LearnerDataError(f"{name} has dimension {a.shape[1]}, expected {want}")
    for name, a in zip(FIELDS, arrs):
        check_finite(name, a)
    return arrs


@dataclass(eq=False)
class TransitionData:
    """Fixed set of transitions (m_t, s_t) -> (m_t1, s_t1), float32, validated."""

    m_t: np.ndarray
    s_t: np.ndarray
    m_t1: np.ndarray
    s_t1: np.ndarray

    def __post_init__(self):
        self.m_t, self.s_t, self.m_t1, self.s_t1 = validate_arrays(self.m_t, self.s_t, self.m_t1, self.s_t1)

    @classmethod
    def from_batch(cls, batch) -> "TransitionData":
        """From any object/dict with fields m_t, s_t, m_t1, s_t1 (e.g. sm_sim's batch)."""
        get = batch.__getitem__ if isinstance(batch, dict) else (lambda k: getattr(batch, k))
        return cls(*(get(k) for k in FIELDS))

    @property
    def motor_dim(self) -> int:
        return self.m_t.shape[1]

    @property
    def sensation_dim(self) -> int:
        return self.s_t.shape[1]

    def __len__(self) -> int:
        return self.m_t.shape[0]

    def arrays(self):
        return self.m_t, self.s_t, self.m_t1, self.s_t1

    def take(self, idx):
        return self.m_t[idx], self.s_t[idx], self.m_t1[idx], self.s_t1[idx]


class ReplayBuffer:
    """Bounded FIFO ring buffer of transitions (oldest overwritten first)."""

    def __init__(self, capacity: int, motor_dim: int, sensation_dim: int, seed: int = 0):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity, self.motor_dim, self.sensation_dim = int(capacity), int(motor_dim), int(sensation_dim)
        dims = (motor_dim, sensation_dim, motor_dim, sensation_dim)
        self._store = [np.zeros((self.capacity, d), np.float32) for d in dims]
        self._size = 0
        self._head = 0  # next write position
        self.total_added = 0
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self._size

    def add(self, m_t, s_t, m_t1, s_t1) -> int:
        """Append a batch (or a single transition); returns the number added."""
        arrs = validate_arrays(m_t, s_t, m_t1, s_t1, self.motor_dim, self.sensation_dim, allow_empty=True)
        n = arrs[0].shape[0]
        if n == 0:
            return 0
        if n >= self.capacity:  # only the newest `capacity` survive
            arrs = [a[-self.capacity:] for a in arrs]
            n_keep = self.capacity
        else:
            n_keep = n
        pos = (self._head + np.arange(n_keep)) % self.capacity
        for store, a in zip(self._store, arrs):
            store[pos] = a
        self._head = int((self._head + n_keep) % self.capacity)
        self._size = min(self.capacity, self._size + n_keep)
        self.total_added += n
        return n

    def take(self, idx):
        """Rows by logical index (0 = oldest kept)."""
        idx = np.asarray(idx)
        start = (self._head - self._size) % self.capacity
        phys = (start + idx) % self.capacity
        return tuple(s[phys] for s in self._store)

    def sample(self, n: int):
        if self._size == 0:
            raise LearnerDataError("replay buffer is empty (0 transitions)")
        return self.take(self.rng.integers(0, self._size, size=n))

    def arrays(self):
        return self.take(np.arange(self._size))

    def to_data(self) -> TransitionData:
        return TransitionData(*self.arrays())
