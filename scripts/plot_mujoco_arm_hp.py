#!/usr/bin/env python3
"""h against p in 3-D for the mujoco_arm world (the README's picture): one trial trained on
transitions of one regime (default MMT), its encoding h of the probe grid beside the grid's tip
positions p, both coloured by p (red with x, green with y, blue with z), so the 3-D structure the
network found, and how far h projected into P lands from p, show at a glance.

    python scripts/plot_mujoco_arm_hp.py            # 100k transitions, 3000 steps, dim_H 3, seed 0 (~1-2 min)
    python scripts/plot_mujoco_arm_hp.py --quick    # 5k transitions, 300 steps (smoke, seconds)

Trial k: world seed k and exploration seed k, as scripts/mujoco_arm_experiments.py and sm-reproduce.
"""
from __future__ import annotations

import argparse
import io
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from PIL import Image  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection  # noqa: E402

from sm_learner import TrainConfig, Trainer, TransitionData  # noqa: E402
from sm_learner.metrics import affine_projection  # noqa: E402
from sm_learner.visual import encoding_points, position_colours  # noqa: E402
from sm_sim import Exploration, make_world  # noqa: E402

DEFAULT_OUT = Path("docs/results/mujoco_arm_hp.png")


def train_trial(seed: int, regime: str, transitions: int, steps: int, dim_h: int) -> dict:
    """One trial: collect, train, encode the probe grid. Returns h, p, Q_p, Q_h, discarded share."""
    world = make_world("mujoco_arm", seed)
    grid, p = world.probe_grid()
    batch = Exploration(world, regime, seed).collect(transitions)
    data = TransitionData.from_batch(batch)
    tr = Trainer(TrainConfig(max_steps=steps, lr_decay_steps=steps, dim_h=dim_h, eval_every=steps),
                 data.motor_dim, data.sensation_dim, members=1, seeds=[seed])
    tr.fit_normalization([data])
    tr.train([data], steps, progress=False)
    q = tr.evaluate(grid, p)[0]
    return {"h": tr.encode(grid), "p": p, "Q_p": float(q["Q_p"]), "Q_h": float(q["Q_h"]),
            "discarded": batch.discarded / max(batch.attempted, 1)}


def plot(trial: dict, out: Path, title: str, view: tuple[float, float] = (38.0, -62.0)) -> Path:
    """Three 3-D panels, coloured by p: the tip positions p, h projected into P (the affine map Q_p
    measures; same view and scale, so the shapes compare directly), and h itself in H (principal
    axes when dim_H > 3)."""
    h, p = np.asarray(trial["h"], dtype=np.float64), np.asarray(trial["p"], dtype=np.float64)
    colours = position_colours(p)
    proj = affine_projection(h, p)
    pts, pca = encoding_points(h)
    fig = plt.figure(figsize=(12, 4.6), dpi=72)
    lo, hi = p.min(axis=0), p.max(axis=0)
    panels = ((p, "p: the tip in the base frame (probe grid)", "xyz"),
              (proj, f"h projected into P: Q_p {trial['Q_p']:.4f}, Q_h {trial['Q_h']:.4f}", "xyz"),
              (pts, "h in H" + (" (3 principal axes)" if pca else ""), "h"))
    for i, (x, name, axes) in enumerate(panels):
        ax = fig.add_subplot(1, 3, i + 1, projection="3d")
        if i == 1:
            ax.add_collection3d(Line3DCollection(np.stack([proj, p], axis=1), colors="0.75", linewidths=0.25))
        ax.scatter(x[:, 0], x[:, 1], x[:, 2], c=colours, s=4, depthshade=False)
        if axes == "xyz":
            ax.set_xlim(lo[0], hi[0]), ax.set_ylim(lo[1], hi[1]), ax.set_zlim(lo[2], hi[2])
            ax.set_box_aspect(hi - lo)
            ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)"), ax.set_zlabel("z (m)")
        else:
            ax.set_box_aspect(np.ptp(x, axis=0) + 1e-9)
            ax.set_xlabel("h1"), ax.set_ylabel("h2"), ax.set_zlabel("h3")
        ax.view_init(elev=view[0], azim=view[1])
        ax.tick_params(labelsize=6)
        ax.set_title(name, fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.02, 1, 0.93))
    out.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    # a 256-colour palette: the picture is committed to docs/, a third of the bytes of full RGBA
    Image.open(buf).convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(out, optimize=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0, help="trial: world and exploration seed")
    ap.add_argument("--regime", default="MMT", choices=("MTM", "MM", "MMT"))
    ap.add_argument("--transitions", type=int, default=None, help="default 100000 (quick 5000)")
    ap.add_argument("--steps", type=int, default=None, help="default 3000 (quick 300)")
    ap.add_argument("--dim-h", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    n = args.transitions or (5000 if args.quick else 100_000)
    steps = args.steps or (300 if args.quick else 3000)
    for name, value in (("--transitions", n), ("--steps", steps), ("--dim-h", args.dim_h)):
        if value <= 0:
            ap.error(f"{name}={value}: must be positive")
    torch.set_num_threads(1)
    t0 = time.time()
    trial = train_trial(args.seed, args.regime, n, steps, args.dim_h)
    title = (f"mujoco_arm {args.regime}, seed {args.seed}: dim_H {args.dim_h}, {n} transitions, {steps} steps "
             f"({len(trial['p'])} probe states, 6 per joint)")
    plot(trial, args.out, title)
    print(f"{title}: Q_p {trial['Q_p']:.4f}  Q_h {trial['Q_h']:.4f}  discarded {trial['discarded']:.0%}  "
          f"{time.time() - t0:.0f} s; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
