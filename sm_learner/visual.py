"""What the evaluator draws (paper, Fig. 4): h in its own space, and h projected into P beside p.

Pure numpy: the evaluator node turns these arrays and marker specs (plain mappings, see
``sm_msgs_py.codecs.encode_markers``) into PointCloud2 and MarkerArray messages.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .metrics import affine_projection


def encoding_points(h: Any) -> tuple[np.ndarray, bool]:
    """(N, 3) float32 points of the encodings h and whether they are principal components.

    dim_H <= 3: h itself, zero-padded to 3 columns (so the points equal the published encoding).
    dim_H > 3: the first three principal components (h centred, projected on the top three right
    singular vectors), each axis' sign fixed so its largest loading is positive, so the picture does
    not flip between evaluations.
    """
    h = np.asarray(h, dtype=np.float64)
    if h.ndim != 2 or h.shape[0] == 0 or h.shape[1] == 0:
        raise ValueError(f"h must be a non-empty (N, dim_H) array, got shape {h.shape}")
    if h.shape[1] <= 3:
        out = np.zeros((h.shape[0], 3), dtype=np.float32)
        out[:, :h.shape[1]] = np.asarray(h, dtype=np.float32)
        return out, False
    centred = h - h.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    axes = vt[:3]
    signs = np.sign(axes[np.arange(3), np.argmax(np.abs(axes), axis=1)])
    axes = axes * np.where(signs == 0, 1.0, signs)[:, None]
    return (centred @ axes.T).astype(np.float32), True


def position_colours(p: Any) -> np.ndarray:
    """(N, 3) RGB in [0, 1] from the true positions, so neighbours in P share a colour and the
    topology of h shows at a glance. 2-D: red grows with x, green with y, blue with neither; 3-D
    (the mujoco_arm world): red with x, green with y, blue with z."""
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] < 2:
        raise ValueError(f"p must be (N, 2) or (N, 3), got shape {p.shape}")
    d = min(p.shape[1], 3)
    lo, hi = p[:, :d].min(axis=0), p[:, :d].max(axis=0)
    u = (p[:, :d] - lo) / np.where(hi > lo, hi - lo, 1.0)
    blue = 0.1 + 0.85 * u[:, 2] if d == 3 else 0.9 - 0.8 * u.mean(axis=1)
    return np.stack([0.1 + 0.85 * u[:, 0], 0.1 + 0.85 * u[:, 1], blue], axis=1)


def projection_markers(h: Any, p: Any, label: str = "") -> tuple[list[dict], np.ndarray]:
    """Marker specs of Fig. 4 (right): p (grey), the affine projection of h into P (the one Q_p
    measures, coloured by p like the point cloud), and a line from each projection to its p; returns
    (specs, projection (N, dim P)). P may be 2-D (drawn in the plane z = 0) or 3-D."""
    p = np.asarray(p, dtype=np.float64)
    proj = affine_projection(h, p)
    colours = position_colours(p)
    extent = float(np.ptp(p, axis=0).max()) or 1.0
    size = 0.025 * extent
    lines = np.empty((2 * len(p), p.shape[1]))
    lines[0::2], lines[1::2] = proj, p
    specs: list[dict] = [
        {"ns": "position", "type": "sphere_list", "points": p, "color": (0.75, 0.75, 0.75, 1.0), "scale": (size,) * 3},
        {"ns": "projection", "type": "sphere_list", "points": proj, "colors": colours, "scale": (0.8 * size,) * 3},
        {"ns": "error", "type": "line_list", "points": lines, "color": (0.5, 0.5, 0.5, 0.8),
         "scale": (0.15 * size, 0.0, 0.0)},
    ]
    if label:
        top = p.max(axis=0)
        z = float(top[2]) + 3 * size if p.shape[1] >= 3 else 0.0     # 3-D: above the positions
        specs.append({"ns": "label", "type": "text", "text": label, "position": (p[:, 0].mean(), top[1] + 3 * size, z),
                      "scale": (0.0, 0.0, 2.5 * size), "color": (1.0, 1.0, 1.0, 1.0)})
    return specs, proj
