#!/usr/bin/env python3
"""What sets the discrete world's MTM Q_p level (ours ~0.19, the paper's ~0.13)?

A controlled experiment on the 125-state probe grid of the discrete world (m1, m2 in
{0, 1, 4, 9, 16}, p = sqrt(m1, m2); the superfluous m3 in {0..4}). Three groups:

1. no-learning baselines: h = the normalised motor m; h = normalised (m1, m2) only; h = a
   random linear map of m; h = the untrained network's encoding (SELU and ReLU, each m3 coding);
2. trained MTM (the real :class:`Trainer`, as ``sm-reproduce`` builds it) with m3 coded as the
   world does ({0..4}), coded like m1 and m2 ({0, 1, 4, 9, 16}: the transitions' and probes' m3
   column squared; the world is unchanged because m3 has no effect), and without m3 (constant 0);
3. drift: Q_p over the training steps (the Trainer's evaluations, step 0 = initialisation), for
   the run length of the default schedule and a longer one (SELU and ReLU: the paper's Q_h overshoot).

Why these: under MTM the environment moves before every command, so the sensation carries almost
nothing about the motor command and the encoder is not pushed towards p; what it ends with is
its initial map of m, drifted. Affine maps of m leave Q_p unchanged (Q_p first fits an affine map
H -> P), so h = m, h = (m1, m2) and a random (invertible) linear map share one Q_p, computable in
closed form; the network's nonlinearity and the coding of m3 are what can move it away.

Every random choice comes from ``--seed``: trial k uses world, exploration and learner seed
``seed + k`` (as ``sm-reproduce`` does), the random linear map a generator seeded ``seed + k``.
Writes ``<out>/mtm_level.json`` (every per-trial value) and ``<out>/mtm_level.png``; prints the
summary table. ``--quick`` is the test's size (seconds).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sm_learner.data import TransitionData  # noqa: E402
from sm_learner.metrics import dissimilarities  # noqa: E402
from sm_learner.normalization import Normalizer  # noqa: E402
from sm_learner.run import Schedule  # noqa: E402
from sm_learner.trainer import Trainer  # noqa: E402
from sm_sim import Exploration, make_world  # noqa: E402

CODINGS = ("m3_linear", "m3_squared", "m3_constant")   # today's {0..4}; like m1/m2; no m3
CODING_WORDS = {"m3_linear": "m3 in {0..4} (today)", "m3_squared": "m3 in {0,1,4,9,16}",
                "m3_constant": "no m3 (constant)"}
PAPER_MTM_Q_P = 0.13


def code_m3(m: np.ndarray, coding: str) -> np.ndarray:
    """The motor array with its m3 column recoded (m1, m2 untouched; m3 never affects p or s)."""
    m = np.array(m, dtype=np.float64, copy=True)
    if coding == "m3_squared":
        m[:, 2] = m[:, 2] ** 2
    elif coding == "m3_constant":
        m[:, 2] = 0.0
    elif coding != "m3_linear":
        raise ValueError(f"coding={coding!r}: one of {CODINGS}")
    return m


def analytic_q_p_motor() -> float:
    """Q_p of h = m on the probe grid, without the metrics module: over the full factorial grid
    the m-components are orthogonal, so the affine fit H -> P is per coordinate the 1-D fit of
    sqrt(v) on v, v in {0, 1, 4, 9, 16}; then the paper's mean |D - D^P| / max D^P."""
    v = np.arange(5.0) ** 2
    b, a = np.polyfit(v, np.sqrt(v), 1)
    k1, k2, _ = np.meshgrid(np.arange(5.0), np.arange(5.0), np.arange(5.0), indexing="ij")
    p = np.stack([k1.ravel(), k2.ravel()], 1)
    ph = a + b * p ** 2
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    dh = np.linalg.norm(ph[:, None] - ph[None], axis=-1)
    return float(np.abs(dh - d).mean() / d.max())


def collect(seed: int, n: int) -> tuple[TransitionData, np.ndarray, np.ndarray]:
    """MTM transitions of trial ``seed`` (as sm-reproduce collects them), the probe grid, positions."""
    w = make_world("discrete", seed)
    batch = Exploration(w, "MTM", seed).collect(n)
    g, p = w.probe_grid()
    return TransitionData.from_batch(batch), g, p


def recoded(d: TransitionData, coding: str) -> TransitionData:
    return TransitionData(code_m3(d.m_t, coding).astype(np.float32), d.s_t,
                          code_m3(d.m_t1, coding).astype(np.float32), d.s_t1)


def q(h: np.ndarray, p: np.ndarray) -> dict:
    return dissimilarities(h, p)


def baselines(seeds: list[int], grid: np.ndarray, pos: np.ndarray) -> dict[str, dict]:
    """The no-learning encodings of group 1 (except the network's, see :func:`untrained`)."""
    mn = Normalizer.fit(grid).apply(grid).astype(np.float64)   # the grid spans the data's range
    out = {"h = m (normalised)": [], "h = (m1, m2)": [], "h = random linear map of m": []}
    for s in seeds:
        out["h = m (normalised)"].append(q(mn, pos))
        out["h = (m1, m2)"].append(q(mn[:, :2], pos))
        a = np.random.default_rng(s).standard_normal((3, 3))
        out["h = random linear map of m"].append(q(mn @ a, pos))
    return {k: _stack(v) for k, v in out.items()}


def _stack(qs: list[dict]) -> dict:
    return {"Q_p": [x["Q_p"] for x in qs], "Q_h": [x["Q_h"] for x in qs]}


def make_trainer(data: list[TransitionData], seeds: list[int], steps: int, activation: str,
                 eval_every: int) -> Trainer:
    """A Trainer as sm-reproduce's run_case builds it (LR decayed over the whole run)."""
    cfg = Schedule(steps, eval_every).config(dim_h=3, activation=activation, seed=seeds[0])
    tr = Trainer(cfg, data[0].motor_dim, data[0].sensation_dim, members=len(seeds), seeds=seeds)
    tr.fit_normalization(data)
    return tr


def untrained(data: dict[str, list], seeds: list[int], grids: dict[str, np.ndarray], pos: np.ndarray) -> dict:
    """h = the untrained network's encoding, per activation and m3 coding."""
    out = {}
    for act in ("selu", "relu"):
        for c in CODINGS:
            tr = make_trainer(data[c], seeds, 1, act, 1)
            h = tr.encode(np.stack([grids[c]] * len(seeds)))
            h = h[None] if len(seeds) == 1 else h
            out[f"untrained {act.upper()}, {CODING_WORDS[c]}"] = _stack([q(h[i], pos) for i in range(len(seeds))])
    return out


def trained(data: list[TransitionData], seeds: list[int], grid: np.ndarray, pos: np.ndarray, steps: int,
            eval_every: int, activation: str = "selu") -> dict:
    """Train MTM and keep the evaluation history: step 0 is the initialisation."""
    tr = make_trainer(data, seeds, steps, activation, eval_every)
    grids = np.stack([grid] * len(seeds))
    positions = np.stack([pos] * len(seeds))
    hist: dict[str, list] = {"step": [], "Q_p": [], "Q_h": [], "loss": []}

    def log(t: Trainer, step: int, losses) -> None:
        qs = t.evaluate(grids, positions)
        hist["step"].append(int(step))
        hist["Q_p"].append([x["Q_p"] for x in qs])
        hist["Q_h"].append([x["Q_h"] for x in qs])
        hist["loss"].append([float(v) for v in np.asarray(losses)])

    log(tr, 0, tr.last_loss)
    t0 = time.time()
    tr.train(data, n_steps=steps, callback=log, progress=False, eval_every=eval_every)
    train_s = time.time() - t0
    if hist["step"][-1] != tr.step_count:
        log(tr, tr.step_count, tr.last_loss)
    return {"Q_p": hist["Q_p"][-1], "Q_h": hist["Q_h"][-1], "loss": hist["loss"][-1], "steps": int(tr.step_count),
            "train_s": round(train_s, 2), "model_steps_s": round(steps * len(seeds) / max(train_s, 1e-9), 1),
            "history": hist}


def run(seed: int, trials: int, transitions: int, steps: int, long_steps: int, eval_every: int) -> dict:
    seeds = [seed + k for k in range(trials)]
    t0 = time.time()
    raw, grid, pos = [], None, None
    for s in seeds:
        d, grid, pos = collect(s, transitions)
        raw.append(d)
    collect_s = time.time() - t0
    data = {c: [recoded(d, c) for d in raw] for c in CODINGS}
    grids = {c: code_m3(grid, c) for c in CODINGS}
    res = {"config": {"seed": seed, "trials": trials, "transitions": transitions, "steps": steps,
                      "long_steps": long_steps, "eval_every": eval_every, "seeds": seeds},
           "analytic": {"Q_p of h = m": analytic_q_p_motor()},
           "baselines": {**baselines(seeds, grid, pos), **untrained(data, seeds, grids, pos)},
           "trained": {}, "collect_s": round(collect_s, 2), "load_average": list(os.getloadavg())}
    for c in CODINGS:
        res["trained"][f"MTM {CODING_WORDS[c]}, {steps} steps"] = trained(data[c], seeds, grids[c], pos, steps,
                                                                           eval_every)
    if long_steps:   # the drift over a longer run, SELU against ReLU (the paper's Q_h overshoot)
        c = "m3_linear"
        for act in ("selu", "relu"):
            res["trained"][f"MTM {act.upper()} {CODING_WORDS[c]}, {long_steps} steps"] = trained(
                data[c], seeds, grids[c], pos, long_steps, max(eval_every, long_steps // 60), act)
    res["load_average_end"] = list(os.getloadavg())
    return res


def summary_lines(res: dict) -> list[str]:
    def ms(v):
        return f"{np.mean(v):.4f} ± {np.std(v, ddof=1) if len(v) > 1 else 0.0:.4f}"

    lines = [f"analytic Q_p of h = m: {res['analytic']['Q_p of h = m']:.4f}",
             f"{'encoding':58s} {'Q_p':>17s} {'Q_h':>17s}"]
    for k, v in res["baselines"].items():
        lines.append(f"{k:58s} {ms(v['Q_p']):>17s} {ms(v['Q_h']):>17s}")
    for k, v in res["trained"].items():
        q0 = np.mean(v["history"]["Q_p"][0])
        lines.append(f"{k:58s} {ms(v['Q_p']):>17s} {ms(v['Q_h']):>17s}  (Q_p at step 0: {q0:.4f}; "
                     f"loss {np.mean(v['loss']):.3f}; {v['model_steps_s']:.0f} model-steps/s)")
    return lines


def figure(res: dict, path: Path) -> None:
    """Left: final Q_p per encoding (dots = trials); middle and right: Q_p and Q_h over training
    (mean ± std; step 0 = initialisation)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b, c) = plt.subplots(1, 3, figsize=(13, 4.2), gridspec_kw={"width_ratios": [1.3, 1, 1]})
    items = list(res["baselines"].items()) + list(res["trained"].items())
    for i, (k, v) in enumerate(items):
        colour = "tab:blue" if k in res["trained"] else "tab:gray"
        a.plot(v["Q_p"], [i] * len(v["Q_p"]), "o", ms=3, color=colour, alpha=0.6)
        a.plot([np.mean(v["Q_p"])], [i], "|", ms=12, mew=2, color="k")
    a.axvline(PAPER_MTM_Q_P, color="tab:red", ls="--", lw=1, label="paper MTM ≈ 0.13")
    a.axvline(res["analytic"]["Q_p of h = m"], color="tab:green", ls=":", lw=1, label="h = m (closed form)")
    a.set_yticks(range(len(items)))
    a.set_yticklabels([k for k, _ in items], fontsize=6.5)
    a.invert_yaxis()
    a.set_xlabel("Q_p on the 125-state probe grid")
    a.legend(fontsize=7, loc="upper right")
    for ax, key in ((b, "Q_p"), (c, "Q_h")):
        for k, v in res["trained"].items():
            st = np.array(v["history"]["step"])
            qv = np.array(v["history"][key])
            m, sd = qv.mean(1), qv.std(1)
            ax.plot(st, m, label=k.replace("MTM ", ""), lw=1.2)
            ax.fill_between(st, m - sd, m + sd, alpha=0.15)
        ax.set_xlabel("training step (step 0 = initialisation)")
        ax.set_ylabel(f"{key} (mean ± std over trials)")
    b.axhline(PAPER_MTM_Q_P, color="tab:red", ls="--", lw=1)
    b.legend(fontsize=6)
    fig.suptitle(f"Discrete world, MTM: what sets the Q_p level ({res['config']['trials']} trials)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="test size: 2 trials, 2,000 transitions, 60 steps")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trials", type=int, default=None, help="default 5 (quick: 2)")
    ap.add_argument("--transitions", type=int, default=None, help="default 100,000 (quick: 2,000)")
    ap.add_argument("--steps", type=int, default=None, help="default 3,000, the default schedule's (quick: 60)")
    ap.add_argument("--long-steps", type=int, default=None, help="longer runs, today's coding, SELU and ReLU "
                    "(default 12,000; quick: 0, none)")
    ap.add_argument("--eval-every", type=int, default=None, help="default 250 (quick: 20)")
    ap.add_argument("--out", default="runs/mtm_level")
    ap.add_argument("--figure", default=None, help="PNG path (default <out>/mtm_level.png)")
    args = ap.parse_args(argv)
    q_ = args.quick
    trials = args.trials or (2 if q_ else 5)
    if trials < 2:
        ap.error("--trials: need at least 2")
    res = run(args.seed, trials, args.transitions or (2_000 if q_ else 100_000), args.steps or (60 if q_ else 3_000),
              args.long_steps if args.long_steps is not None else (0 if q_ else 12_000),
              args.eval_every or (20 if q_ else 250))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mtm_level.json").write_text(json.dumps(res, indent=1))
    figure(res, Path(args.figure) if args.figure else out / "mtm_level.png")
    print("\n".join(summary_lines(res)))
    print(f"load average at start {res['load_average']}, at end {res['load_average_end']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
