#!/usr/bin/env python3
"""Pictures of the worlds: PNGs of the arm room (distance rays and RGB camera) and the
discrete world's sensory channels.  Usage: plot_worlds.py --out DIR --seed N"""
from __future__ import annotations

import argparse
import math
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from sm_sim import make_world  # noqa: E402
from sm_sim.worlds.arm import WALL_COLOURS  # noqa: E402


def _pick_valid_motor(world, rng, translation):
    for _ in range(1000):
        m = world.sample_motor(rng, 1)
        if world.sense(m, translation[None])[1][0]:
            return m[0]
    raise RuntimeError("no valid configuration found")


def draw_room(ax, world, motor, translation, title):
    """Draw in the WORLD frame (arm base at the origin; the room shifted by the translation)."""
    h, t = world.half, translation
    ax.add_patch(Rectangle((-h + t[0], -h + t[1]), 2 * h, 2 * h, fill=False, lw=0))
    walls = {0: [(-h, -h), (-h, h)], 1: [(h, -h), (h, h)], 2: [(-h, -h), (h, -h)], 3: [(-h, h), (h, h)]}
    for i, (a, b) in walls.items():
        ax.plot([a[0] + t[0], b[0] + t[0]], [a[1] + t[1], b[1] + t[1]], color=WALL_COLOURS[i], lw=4)
    for o in world.objects:
        c = np.array(o["center"]) + t
        if o["kind"] == "circle":
            ax.add_patch(Circle(c, o["size"], color=o["colour"], ec="k", lw=0.5))
        else:
            ax.add_patch(Polygon(np.array(o["vertices"]) + t, closed=True, color=o["colour"], ec="k", lw=0.5))
    # arm
    a = np.cumsum(motor)
    pts = np.vstack([[0, 0], np.cumsum(world.segment_lengths[:, None] * np.stack([np.cos(a), np.sin(a)], 1), 0)])
    q = pts[-1] - t
    dist, sid = world.cast(q[None])
    for d, s, ang in zip(dist[0], sid[0], world.ray_angles):
        end = pts[-1] + d * np.array([math.cos(ang), math.sin(ang)])
        col = world.surface_colours[s] if world.sensor == "rgb" and s >= 0 else (0.3, 0.3, 0.3)
        ax.plot([pts[-1, 0], end[0]], [pts[-1, 1], end[1]], color=col, lw=1.2 if world.sensor == "rgb" else 0.8,
                ls="-" if world.sensor == "rgb" else "--")
        ax.plot(*end, "o", color="k", ms=2)
    ax.plot(pts[:, 0], pts[:, 1], "-o", color="k", lw=3, ms=5, zorder=5)
    ax.plot(0, 0, "s", color="m", ms=9, zorder=6, label="arm base")
    reach = Circle((0, 0), world.segment_lengths.sum(), fill=False, ls=":", color="m")
    ax.add_patch(reach)
    lim = h + world.translation_amplitude + 0.5
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="lower right", fontsize=7)


def plot_arm(world, out, seed):
    rng = np.random.default_rng(seed)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.5))
    t0 = np.zeros(2)
    m = _pick_valid_motor(world, rng, t0)
    draw_room(axes[0], world, m, t0, f"{world.name} seed {seed}: zero translation, m={np.round(m, 2)}")
    for _ in range(100):  # a translation at which the sensor can be in the room (up to A it often cannot)
        t1 = world.sample_translation(rng, 1)[0]
        try:
            m1 = _pick_valid_motor(world, rng, t1)
            break
        except RuntimeError:
            continue
    draw_room(axes[1], world, m1, t1, f"translated room t={np.round(t1, 2)}")
    if world.sensor == "rgb":
        s, _ = world.sense(m1[None], t1[None])
        ins = axes[1].inset_axes([0.02, 0.9, 0.5, 0.07])
        ins.imshow(s[0].reshape(1, -1, 3), aspect="auto")
        ins.set_xticks([])
        ins.set_yticks([])
        ins.set_title("camera pixels", fontsize=7)
    fig.tight_layout()
    path = os.path.join(out, f"{world.name}_seed{seed}.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_discrete(world, out, seed):
    rng = np.random.default_rng(seed)
    t = world.sample_translation(rng, 1)[0].astype(int)
    fig, axes = plt.subplots(1, world.n_channels, figsize=(3.2 * world.n_channels, 3.4))
    g, wsz = world.grid_size, world.window
    for c, ax in enumerate(np.atleast_1d(axes)):
        im = ax.imshow(world.table[:, :, c].T, origin="lower", cmap="viridis")
        for dx in (0, -g, g):               # window drawn on the torus (wrapping copies)
            for dy in (0, -g, g):
                ax.add_patch(Rectangle((t[0] - 0.5 + dx, t[1] - 0.5 + dy), wsz, wsz, fill=False, ec="r", lw=2))
        ax.set_xlim(-0.5, g - 0.5)
        ax.set_ylim(-0.5, g - 0.5)
        ax.set_title(f"channel {c}", fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.suptitle(f"discrete world seed {seed}: {g}x{g} torus, {wsz}x{wsz} window at translation {t.tolist()}",
                 fontsize=10)
    fig.tight_layout()
    path = os.path.join(out, f"discrete_seed{seed}.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    paths = [plot_discrete(make_world("discrete", args.seed), args.out, args.seed),
             plot_arm(make_world("arm", args.seed), args.out, args.seed),
             plot_arm(make_world("arm_rgb", args.seed), args.out, args.seed)]
    for p in paths:
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
