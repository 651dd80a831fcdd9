"""Dissimilarity measures Q_p and Q_h (paper, Sec. "Testing hypothesis").

Q_p = 1/N^2 sum_ij |D^{H->P}_ij - D^P_ij| / max_kl D^P_kl, where H->P is H after
the least-squares affine map (with intercept) that best predicts P from H;
Q_h is the same with the roles of H and P swapped.  Distances are Euclidean
over all N x N pairs (diagonal included, as in the equation).  float64.
"""
from __future__ import annotations

import numpy as np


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
    x = np.asarray(x, dtype=np.float64)
    diff = x[:, None, :] - x[None, :, :]
    return np.sqrt((diff * diff).sum(-1))


def _q(source, target) -> float:
    proj = affine_projection(source, target)
    d_proj = pairwise_distances(proj)
    d_tgt = pairwise_distances(target)
    dmax = d_tgt.max()
    if dmax <= 0:
        raise ValueError("target set has all points identical (max distance 0)")
    return float(np.abs(d_proj - d_tgt).mean() / dmax)


def q_p(h, p) -> float:
    """Dissimilarity measured in P space (H projected onto P)."""
    h, p = _check(h, p)
    return _q(h, p)


def q_h(h, p) -> float:
    """Dissimilarity measured in H space (P projected onto H)."""
    h, p = _check(h, p)
    return _q(p, h)


def dissimilarities(h, p) -> dict:
    h, p = _check(h, p)
    return {"Q_p": _q(h, p), "Q_h": _q(p, h)}
