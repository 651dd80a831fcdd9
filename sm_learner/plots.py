"""PNG figures: training curves (mean ± std over members) and the probe-grid projection."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .history import read_history  # noqa: E402
from .metrics import affine_projection  # noqa: E402


def _save(fig, out_png, title: str | None) -> Path:
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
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


def plot_curves(histories, out_png, title: str | None = None) -> Path:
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
    return _save(fig, out_png, title)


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
    ax1 = fig.add_subplot(1, 2, 2)
    for a, b in zip(proj, p):
        ax1.plot([a[0], b[0]], [a[1], b[1]], color="0.6", lw=0.7)
    ax1.scatter(p[:, 0], p[:, 1], facecolors="none", edgecolors="tab:blue", s=60, label="p (ground truth)")
    ax1.scatter(proj[:, 0], proj[:, 1], c="tab:red", s=10, label="h projected into P")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.legend(fontsize=8)
    ax1.set_title("affine projection of h into P space")
    return _save(fig, out_png, title)
