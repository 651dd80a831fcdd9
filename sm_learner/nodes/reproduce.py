"""The reproduction sweep: worlds x exploration regimes x independent trials, batched.

Every (regime, trial) pair of a world is one member of a single batched :class:`Trainer`
(same mathematics as training each alone, tested), on its own dataset collected by
:class:`sm_sim.Exploration`. Trial k uses world seed ``seed + k`` for every regime (the same
room or grid, explored three ways) and learner seed ``seed + k``; all random parameters are
redrawn between trials. Pure Python: no ROS.

Outputs under ``out/<world>/``: one history CSV per regime, ``curves.png`` (mean ± std of
loss, Q_p, Q_h over trials), ``projection_<regime>.png`` (trial 0) and ``results.json``;
``out/results.md`` holds the table of final values of every world.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from sm_sim import REGIMES, Exploration, make_world

from ..data import TransitionData
from ..history import History
from ..plots import plot_curves, plot_projection
from ..trainer import TrainConfig, Trainer


def run_world(world: str, regimes: list[str], trials: int, transitions: int, steps: int, out: Path,
              seed: int = 0, dim_h: int = 3, eval_every: int = 500, activation: str = "selu",
              device: str | None = None, progress: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    members = [(r, k) for r in regimes for k in range(trials)]
    datasets, grids, positions = [], [], []
    t0 = time.time()
    for r, k in members:
        w = make_world(world, seed + k)
        batch = Exploration(w, r, seed + k).collect(transitions)
        datasets.append(TransitionData.from_batch(batch))
        g, p = w.probe_grid()
        grids.append(g)
        positions.append(p)
        if progress:
            print(f"[sweep] {world} {r} trial {k}: {len(batch)} transitions "
                  f"({batch.discarded} discarded of {batch.attempted} attempted)", file=sys.stderr, flush=True)
    collect_s = time.time() - t0
    config = TrainConfig(max_steps=steps, lr_decay_steps=max(1, steps), dim_h=dim_h, activation=activation,
                         seed=seed, eval_every=eval_every, status_every=max(eval_every, 1))
    trainer = Trainer(config, datasets[0].motor_dim, datasets[0].sensation_dim, members=len(members),
                      seeds=[seed + k for _, k in members], device=device)
    trainer.fit_normalization(datasets)
    grid_stack, pos_stack = np.stack(grids), np.stack(positions)
    histories = {r: History(out / f"{r}.csv", append=False) for r in regimes}

    def evaluate(tr: Trainer, step: int, losses) -> None:
        qs = tr.evaluate(grid_stack, pos_stack)
        lrs = tr.lr()
        for i, (r, k) in enumerate(members):
            histories[r].log(step, k, losses[i], qs[i]["Q_p"], qs[i]["Q_h"], lrs[i])

    t1 = time.time()
    losses = trainer.train(datasets, n_steps=steps, callback=evaluate, progress=progress, eval_every=eval_every)
    if trainer.step_count % eval_every:
        evaluate(trainer, trainer.step_count, losses)
    train_s = time.time() - t1
    for h in histories.values():
        h.close()
    h_final = trainer.encode(grid_stack)
    finals = trainer.evaluate(grid_stack, pos_stack)
    result = {"world": world, "trials": trials, "transitions": transitions, "steps": steps, "dim_h": dim_h,
              "seed": seed, "device": str(trainer.device), "collect_s": round(collect_s, 1),
              "train_s": round(train_s, 1), "regimes": {}}
    for r in regimes:
        idx = [i for i, (rr, _) in enumerate(members) if rr == r]
        qp = np.array([finals[i]["Q_p"] for i in idx])
        qh = np.array([finals[i]["Q_h"] for i in idx])
        lo = np.array([trainer.last_loss[i] for i in idx])
        result["regimes"][r] = {"Q_p": [float(qp.mean()), float(qp.std())], "Q_h": [float(qh.mean()), float(qh.std())],
                                "loss": [float(lo.mean()), float(lo.std())], "Q_p_trials": qp.tolist()}
        plot_projection(h_final[idx[0]], positions[idx[0]], out / f"projection_{r}.png",
                        title=f"{world} {r}, trial 0: h projected into P (dots) vs p (circles)")
    plot_curves({r: out / f"{r}.csv" for r in regimes}, out / "curves.png",
                title=f"{world}: {trials} trial(s), {transitions} transitions, {steps} steps")
    (out / "results.json").write_text(json.dumps(result, indent=2))
    return result


def results_table(results: list[dict]) -> str:
    rows = ["| world | regime | trials | steps | loss | Q_p | Q_h |", "|---|---|---|---|---|---|---|"]
    for res in results:
        for r, v in res["regimes"].items():
            rows.append(f"| {res['world']} | {r} | {res['trials']} | {res['steps']} | {v['loss'][0]:.3g} ± {v['loss'][1]:.2g}"
                        f" | {v['Q_p'][0]:.4f} ± {v['Q_p'][1]:.4f} | {v['Q_h'][0]:.4f} ± {v['Q_h'][1]:.4f} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Reproduce the paper's grid of runs (batched trials).",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--worlds", default="discrete", help="comma list of discrete, arm, arm_rgb")
    ap.add_argument("--regimes", default=",".join(REGIMES))
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--transitions", type=int, default=200_000, help="valid transitions per dataset")
    ap.add_argument("--steps", type=int, default=12_000)
    ap.add_argument("--eval-every", type=int, default=500)
    ap.add_argument("--dim-h", type=int, default=3)
    ap.add_argument("--activation", default="selu", choices=("selu", "relu"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--device", default=None)
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    ap.add_argument("--out", default="runs/reproduce")
    ap.add_argument("--quick", action="store_true", help="tiny sizes (for the tests)")
    args = ap.parse_args(argv)
    if args.quick:
        args.trials, args.transitions, args.steps, args.eval_every = 1, 3000, 200, 100
    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    results = []
    for world in [w.strip() for w in args.worlds.split(",") if w.strip()]:
        results.append(run_world(world, [r.strip() for r in args.regimes.split(",")], args.trials,
                                 args.transitions, args.steps, out / world, args.seed, args.dim_h,
                                 args.eval_every, args.activation, args.device))
    table = results_table(results)
    header = (f"Machine: {platform.platform()}, torch {torch.__version__}, {torch.get_num_threads()} threads, "
              f"device {results[0]['device'] if results else '-'}\n\n")
    (out / "results.md").write_text(header + table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
