"""Dissimilarity measures Q_p and Q_h (paper, Sec. "Testing hypothesis").

Q_p = 1/N^2 sum_ij |D^{H->P}_ij - D^P_ij| / max_kl D^P_kl, where H->P is H after
the least-squares affine map (with intercept) that best predicts P from H;
Q_h is the same with the roles of H and P swapped.  Distances are Euclidean
over all N x N pairs (diagonal included, as in the equation).  float64.

Cost: the distance matrices are symmetric with a zero diagonal, so only the N(N-1)/2 pairs
above the diagonal are computed (``scipy.spatial.distance.pdist``, exact coordinate
differences, no Gram-matrix shortcut) and the mean is 2 * sum / N^2 -- the same value as
the full-matrix formula up to summation order (~1e-16 relative).  The target distances
of a fixed probe grid (D^P for Q_p) can be kept in a :class:`DistanceCache` across
evaluations.  On the arm's 512-state grid this is ~30x cheaper than the full-matrix
formula (``pairwise_distances``), which is kept as the reference.
"""
from __future__ import annotations

import hashlib

import numpy as np
from scipy.spatial.distance import pdist


def _check(h, p):
    h = np.asarray(h, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    for name, a in (("h", h), ("p", p)):
        if a.ndim != 2:
            raise ValueError(f"{name} must be 2-D (N, d), got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"{name} has {int((~np.isfinite(a)).sum())} non-finite values")
    if h.shape[0] != p.shape[0]:
        raise ValueError(f"h and p need the same number of samples, got {h.shape[0]} and {p.shape[0]}")
    if h.shape[0] < 2:
        raise ValueError(f"need at least 2 samples, got {h.shape[0]}")
    return h, p


def affine_projection(x, y) -> np.ndarray:
    """Least-squares affine image of x in y's space: [x, 1] @ A, A = argmin |[x,1]A - y|."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    xa = np.hstack([x, np.ones((x.shape[0], 1))])
    coef, *_ = np.linalg.lstsq(xa, y, rcond=None)
    return xa @ coef


def pairwise_distances(x) -> np.ndarray:
    """Full N x N Euclidean distance matrix (the reference formulation; see module docstring)."""
    x = np.asarray(x, dtype=np.float64)
    diff = x[:, None, :] - x[None, :, :]
    return np.sqrt((diff * diff).sum(-1))


def condensed_distances(x) -> np.ndarray:
    """Distances of the N(N-1)/2 pairs i < j (row-major upper triangle), float64."""
    return pdist(np.ascontiguousarray(x, dtype=np.float64))


class DistanceCache:
    """Condensed target distances and their maximum, kept per distinct point set.

    Why: D^P of a fixed probe grid is the same at every evaluation; keyed by the bytes of
    the array, so a changed grid is simply a new entry.  Holds at most ``size`` entries."""

    def __init__(self, size: int = 64):
        self.size = int(size)
        self._store: dict = {}

    def get(self, x: np.ndarray):
        key = (x.shape, hashlib.blake2b(np.ascontiguousarray(x).tobytes(), digest_size=16).digest())
        hit = self._store.get(key)
        if hit is None:
            d = condensed_distances(x)
            hit = (d, float(d.max()) if d.size else 0.0)
            if len(self._store) >= self.size:
                self._store.pop(next(iter(self._store)))
            self._store[key] = hit
        return hit


def _q(source, target, cache: DistanceCache | None = None) -> float:
    n = target.shape[0]
    d_proj = condensed_distances(affine_projection(source, target))
    if cache is None:
        d_tgt = condensed_distances(target)
        dmax = float(d_tgt.max())
    else:
        d_tgt, dmax = cache.get(target)
    if dmax <= 0:
        raise ValueError("target set has all points identical (max distance 0)")
    # full-matrix mean: both triangles (equal) plus a zero diagonal
    return float(2.0 * np.abs(d_proj - d_tgt).sum() / (n * n) / dmax)


def q_p(h, p) -> float:
    """Dissimilarity measured in P space (H projected onto P)."""
    h, p = _check(h, p)
    return _q(h, p)


def q_h(h, p) -> float:
    """Dissimilarity measured in H space (P projected onto H)."""
    h, p = _check(h, p)
    return _q(p, h)


def dissimilarities(h, p, cache: DistanceCache | None = None) -> dict:
    """Q_p and Q_h of encodings h (N, dim_h) against positions p (N, dim_p).  ``cache``
    keeps D^P between calls with the same probe grid (optional; same values)."""
    h, p = _check(h, p)
    return {"Q_p": _q(h, p, cache), "Q_h": _q(p, h)}


def dissimilarities_many(h, p, cache: DistanceCache | None = None) -> list[dict]:
    """Q_p and Q_h per member: h (K, N, dim_h), p (K, N, dim_p) or one grid (N, dim_p)."""
    h = np.asarray(h)
    p = np.asarray(p)
    return [dissimilarities(h[k], p[k] if p.ndim == 3 else p, cache) for k in range(h.shape[0])]


def principal_components(h, k: int) -> np.ndarray:
    """h (N, dim_h) projected onto its top ``k`` principal components over the N states.

    Why: Q_h measures distances in all of H; with dim_H above the position's dimension, spread
    along directions the predictor hardly uses counts as much as the position-like part. Q_h on
    the top k = dim(p) components (``q_h(principal_components(h, p.shape[1]), p)``) is shown
    beside the paper's Q_h, never instead of it."""
    h = np.asarray(h, dtype=np.float64)
    if h.ndim != 2 or not 1 <= k <= h.shape[1]:
        raise ValueError(f"k={k}: must be in 1..{h.shape[1] if h.ndim == 2 else '?'} for h of shape {h.shape}")
    centred = h - h.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return centred @ vt[:k].T
