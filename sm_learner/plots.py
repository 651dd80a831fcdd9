"""Figures (PNG, and SVG on request): training curves (mean ± std over members), the probe-grid
projection, the paper-style three-space view and several trials side by side."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .history import read_history  # noqa: E402
from .metrics import affine_projection  # noqa: E402


def _save(fig, out_png, title: str | None, svg: bool = False) -> Path:
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    if svg:
        fig.savefig(out.with_suffix(".svg"))
    plt.close(fig)
    return out


def _mean_std(hist, key):
    steps = np.unique(hist["step"])
    mean, std = [], []
    for s in steps:
        v = hist[key][hist["step"] == s]
        v = v[np.isfinite(v)]
        mean.append(v.mean() if v.size else np.nan)
        std.append(v.std() if v.size else np.nan)
    return steps, np.array(mean), np.array(std)


def plot_curves(histories, out_png, title: str | None = None, svg: bool = False) -> Path:
    """``histories``: a CSV path / read_history dict, or a dict label -> one of
    those (e.g. {"MTM": ..., "MM": ..., "MMT": ...}).  Three panels: loss (log),
    Q_p, Q_h versus step, mean ± std over members."""
    if not isinstance(histories, dict) or "step" in histories:
        histories = {"": histories}
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for label, h in histories.items():
        if not isinstance(h, dict):
            h = read_history(h)
        for ax, key in zip(axes, ("loss", "Q_p", "Q_h")):
            steps, m, s = _mean_std(h, key)
            ok = np.isfinite(m)
            if not ok.any():
                continue
            line, = ax.plot(steps[ok], m[ok], label=label or None)
            lo = m[ok] - s[ok]
            if key == "loss":
                lo = np.maximum(lo, m[ok] * 1e-3)
            ax.fill_between(steps[ok], lo, m[ok] + s[ok], alpha=0.25, color=line.get_color())
    for ax, key in zip(axes, ("loss", "Q_p", "Q_h")):
        ax.set_xlabel("step")
        ax.set_title(key)
        ax.grid(alpha=0.3)
    axes[0].set_yscale("log")
    if any(histories):
        axes[0].legend()
    return _save(fig, out_png, title, svg)


def plot_projection(h, p, out_png, title: str | None = None) -> Path:
    """Left: h in representation space (3-D if dim_h >= 3, first 3 dims).
    Right: affine projection of h into P space (dots) vs ground truth p (circles),
    joined by error lines (like the paper's projection figure)."""
    h = np.asarray(h, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    proj = affine_projection(h, p)
    fig = plt.figure(figsize=(10, 4.5))
    if h.shape[1] >= 3:
        ax0 = fig.add_subplot(1, 2, 1, projection="3d")
        ax0.scatter(h[:, 0], h[:, 1], h[:, 2], c="tab:red", s=10)
    else:
        ax0 = fig.add_subplot(1, 2, 1)
        ax0.scatter(h[:, 0], h[:, 1] if h.shape[1] > 1 else np.zeros(len(h)), c="tab:red", s=10)
    ax0.set_title("representation h")
    _position_panel(_axes(fig, 2, 2, p.shape[1]), proj, p, "affine projection of h into P space")
    return _save(fig, out_png, title)


def _position_panel(ax, h_in_p, p, title: str) -> None:
    """P space: ground-truth p (circles), h projected into P (dots), error lines between them;
    a 3-D P (the mujoco_arm world's tip) on 3-D axes (see ``_axes``)."""
    _links(ax, h_in_p, p, lw=0.6)
    _scatter(ax, p, facecolors="none", edgecolors="tab:blue", s=50, label="p (ground truth)")
    _scatter(ax, h_in_p, c="tab:red", s=8, label="h projected into P")
    _equal_aspect(ax, p)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(title)


def _links(ax, a, b, lw: float = 0.6, color: str = "0.6") -> None:
    """Error lines from each a to its b, drawn as one collection (fast, also in SVG)."""
    segs = np.stack([a, b], axis=1)
    if segs.shape[2] >= 3:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection
        ax.add_collection(Line3DCollection(segs[:, :, :3], colors=color, linewidths=lw))
    else:
        from matplotlib.collections import LineCollection
        ax.add_collection(LineCollection(segs[:, :, :2], colors=color, linewidths=lw))


def _to3(x: np.ndarray) -> np.ndarray:
    """At most 3 coordinates to draw: the principal axes when there are more (dim_H 25)."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape[1] <= 3:
        return x
    xc = x - x.mean(0)
    _, _, vt = np.linalg.svd(xc, full_matrices=False)
    return xc @ vt[:3].T


def _scatter(ax, x, **kw):
    x = _to3(x)
    if x.shape[1] >= 3:
        ax.scatter(x[:, 0], x[:, 1], x[:, 2], **kw)
    else:
        ax.scatter(x[:, 0], x[:, 1] if x.shape[1] > 1 else np.zeros(len(x)), **kw)


def _axes(fig, n, i, dim, rows: int = 1):
    return fig.add_subplot(rows, n, i, projection="3d") if dim >= 3 else fig.add_subplot(rows, n, i)


def _equal_aspect(ax, p) -> None:
    """Equal scale on every axis of P, so distances look like distances (2-D or 3-D axes)."""
    if getattr(ax, "name", "") == "3d":
        ax.set_box_aspect(np.ptp(np.asarray(p, dtype=np.float64)[:, :3], axis=0) + 1e-9)
    else:
        ax.set_aspect("equal", adjustable="datalim")


def plot_paper_projection(motor, h, p, out_png, title: str | None = None, svg: bool = False) -> Path:
    """The paper's projection figure for one trial, three panels: the regular motor sampling
    (normalised to [-1, 1]), the encoding h with the positions p projected into H, and the
    positions p with h projected into P (error lines join each projection to its target)."""
    m = np.asarray(motor, dtype=np.float64)
    span = np.where(np.ptp(m, 0) > 0, np.ptp(m, 0), 1.0)
    m = 2 * (m - m.min(0)) / span - 1
    h = np.asarray(h, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    h_in_p = affine_projection(h, p)
    p_in_h = affine_projection(p, h)
    fig = plt.figure(figsize=(15, 4.8))
    ax = _axes(fig, 3, 1, m.shape[1])
    _scatter(ax, m, c="tab:blue", s=8)
    ax.set_title("regular motor sampling m (normalised)")
    ax = _axes(fig, 3, 2, min(h.shape[1], 3))
    h3, ph3 = _to3(np.vstack([h, p_in_h]))[: len(h)], _to3(np.vstack([h, p_in_h]))[len(h):]
    _links(ax, h3, ph3, lw=0.5, color="0.7")
    _scatter(ax, h3, c="tab:red", s=8, label="h")
    _scatter(ax, ph3, facecolors="none", edgecolors="tab:blue", s=30, label="p projected into H")
    ax.set_title("representation space H" + (f" (3 principal axes of {h.shape[1]})" if h.shape[1] > 3 else ""))
    ax.legend(fontsize=7, loc="upper right")
    _position_panel(_axes(fig, 3, 3, p.shape[1]), h_in_p, p, "position space P")
    return _save(fig, out_png, title, svg)


def plot_spread(hs, ps, labels, out_png, title: str | None = None, svg: bool = False) -> Path:
    """Several trials side by side: h in H space (top) and h projected into P (bottom)."""
    n = len(hs)
    fig = plt.figure(figsize=(4 * n, 7.5))
    for i, (h, p, lab) in enumerate(zip(hs, ps, labels)):
        h = np.asarray(h, dtype=np.float64)
        ax = fig.add_subplot(2, n, i + 1, projection="3d") if h.shape[1] >= 3 else fig.add_subplot(2, n, i + 1)
        _scatter(ax, h, c="tab:red", s=6)
        ax.set_title(f"{lab}: h")
        proj = affine_projection(h, p)
        ax = _axes(fig, n, n + i + 1, np.shape(p)[1], rows=2)
        _scatter(ax, p, facecolors="none", edgecolors="tab:blue", s=30)
        _scatter(ax, proj, c="tab:red", s=5)
        _equal_aspect(ax, p)
        ax.set_title(f"{lab}: h projected into P")
    return _save(fig, out_png, title, svg)
