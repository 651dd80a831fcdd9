"""``sm-reproduce``: the paper's grid of experiments, 10 trials per case, batched, resumable.

It joins the world (:mod:`sm_sim`) and the method (:mod:`sm_learner`), so it lives in
``sm_learner/experiment/``, not in the learning core. Parts run in this process, in ``--jobs``
child processes (one thread each), or as tasks on a Ray cluster (``--ray``, :mod:`.cluster`).

Cases (``--cases`` picks some, by name):

* ``discrete``: the discrete world under MTM, MM and MMT;
* ``arm``: the arm in a room (10 distance sensors) under MTM, MM and MMT;
* ``arm_rgb_h25`` and ``arm_rgb_h3``: the arm with the 16-pixel RGB camera under MMT, dim_H 25 and 3;
* ``discrete_MTM_selu`` and ``discrete_MTM_relu``: the discrete world under MTM over a longer
  run, SELU against ReLU (the paper's Q_h overshoot);
* ``mujoco_arm`` and ``mujoco_arm_h8`` (beyond the paper, when the mujoco extra is installed): the
  3-D MuJoCo arm in a room under MTM, MM and MMT, dim_H 3 and 8.

Every (regime, trial) pair of a case is one member of one batched :class:`Trainer`, on its own
dataset. Trial k draws every random parameter again: world seed, exploration seed and learner
seed are all ``seed + k`` (so the three regimes of a trial explore the same room or grid).

Output (``--out``, default ``runs/reproduce``): per case ``<case>/<regime>.csv`` (history,
member = trial), ``<case>/result.json``, ``<case>/final.npz`` (probe grid, positions and final
encodings of every trial), ``<case>/checkpoint.pt`` while it runs; figures under
``figures/`` (PNG; SVG too with ``--svg``) and ``results.md`` (table beside the paper, time per case, machine,
one-sided Mann-Whitney U verdicts). A second call with the same options resumes: finished
cases are kept, an interrupted case continues from its last checkpoint.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import platform
import signal
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from sm_msgs_py import signals
from sm_sim import Exploration, make_world

from ..data import TransitionData
from ..history import History, truncate_history
from ..metrics import dissimilarities
from ..device import apply_thread_policy
from ..trainer import TrainConfig, Trainer
from .outputs import write_atomic, write_json

# Per (case, regime) part: every regime of a case trains as its own batched Trainer (its trials
# batched), so parts can run in parallel processes (--jobs) and resume independently.
RESULT = "result_{}.json"
CHECKPOINT = "checkpoint_{}.pt"
FINAL = "final_{}.npz"

# The paper's values (../shared/paper_results.md): (loss, Q_p, Q_h); None where it gives none.
PAPER = {
    ("discrete", "MTM"): ("≈ 0.7", "≈ 0.13", "> 0.12"),
    ("discrete", "MM"): ("~1e-8", "≈ 0.07", "≈ 0.1"),
    ("discrete", "MMT"): ("≈ 3e-6", "≈ 2e-3", "≈ 3e-3"),
    ("arm", "MTM"): ("≈ 1.0", "≈ 0.12", "≈ 0.12"),
    ("arm", "MM"): ("≈ 0.07", "≈ 0.09", "≈ 0.12"),
    ("arm", "MMT"): ("≈ 0.25", "≈ 0.014", "≈ 0.014"),
    ("arm_rgb_h25", "MMT"): ("≈ 2.1", "≈ 0.014", "≈ 0.014"),
    ("arm_rgb_h3", "MMT"): ("—", "qualitatively similar", "—"),
    ("discrete_MTM_selu", "MTM"): ("≈ 0.7", "≈ 0.13", "overshoot ≈ 0.2 early, then ≈ 0.12"),
    ("discrete_MTM_relu", "MTM"): ("—", "no qualitative difference", "no overshoot"),
}


KEY_FIELDS = ("name", "world", "regimes", "steps", "transitions", "trials", "dim_h", "activation",
              "lr_decay_steps", "eval_every")


@dataclass
class Case:
    """One batched run: a world under some regimes, ``trials`` trials each."""

    name: str
    world: str
    regimes: tuple
    steps: int
    transitions: int
    trials: int = 10
    dim_h: int = 3
    activation: str = "selu"
    lr_decay_steps: int = 0          # 0: the whole run (short runs); the paper: 1e6 of its 2e6 steps
    eval_every: int = 500

    @property
    def members(self) -> list[tuple[str, int]]:
        return [(r, k) for r in self.regimes for k in range(self.trials)]

    def parts(self) -> list["Case"]:
        """One single-regime case per regime (what trains as one batched Trainer)."""
        return [replace(self, regimes=(r,)) for r in self.regimes]

    @property
    def tag(self) -> str:
        return "_".join(self.regimes)

    def config_key(self, seed: int) -> dict:
        """What determines the result: a finished case or a checkpoint is reused only when this
        matches (the world's parameters included, so a changed world default reruns the case)."""
        d = {k: getattr(self, k) for k in KEY_FIELDS}
        d["regimes"] = list(self.regimes)
        d["seed"] = seed
        params = json.dumps(make_world(self.world, seed).params(), sort_keys=True, default=str)
        d["world_params_sha256"] = hashlib.sha256(params.encode()).hexdigest()[:16]
        return d


def schedule(mode: str = "default", trials: int | None = None, scale: float = 1.0) -> dict[str, Case]:
    """The cases of a run. ``default``: the paper's metric result within 75 minutes on 2 idle CPU cores; ``paper``: the
    paper's 2e6 steps on 3e6 transitions (a GPU's work); ``quick``: the CI smoke size. ``scale``
    multiplies every case's steps (a longer run on a faster or idler machine)."""
    decay = 0
    if mode == "paper":
        st = dict(discrete=2_000_000, arm=2_000_000, rgb=2_000_000, long=4_000_000)
        n, ev, tr, decay = 3_000_000, 10_000, 10, 1_000_000
    elif mode == "quick":
        st = dict(discrete=200, arm=200, rgb=100, long=200)
        n, ev, tr = 3_000, 100, 2
    else:
        # Long enough for the paper's metric result (calibrated with 3 trials: MMT Q_p 0.0013 on
        # the discrete world, 0.0116 on the arm, 0.0114 with the RGB camera at dim_H 25 after
        # 24,000 steps; 12,000 missed all three; MM's loss 7e-7), the SELU/ReLU case long enough
        # for its Q_h curves. Predicted 39-46 min with --jobs 2 on an idle 2-core machine
        # (~1,000 model-steps/s per core at 10 members; docs/reproduction.md).
        st = dict(discrete=24_000, arm=24_000, rgb=24_000, long=40_000)
        n, ev, tr = 100_000, 250, 10
    st = {k: max(1, int(round(v * scale))) for k, v in st.items()}
    tr = trials or tr
    kw = dict(eval_every=ev, lr_decay_steps=decay)
    cases = [
        Case("discrete", "discrete", ("MTM", "MM", "MMT"), st["discrete"], n, tr, **kw),
        Case("arm", "arm", ("MTM", "MM", "MMT"), st["arm"], n, tr, **kw),
        Case("arm_rgb_h25", "arm_rgb", ("MMT",), st["rgb"], n, tr, dim_h=25, **kw),
        Case("arm_rgb_h3", "arm_rgb", ("MMT",), st["rgb"], n, tr, dim_h=3, **kw),
        Case("discrete_MTM_selu", "discrete", ("MTM",), st["long"], n, tr, activation="selu", **kw),
        Case("discrete_MTM_relu", "discrete", ("MTM",), st["long"], n, tr, activation="relu", **kw),
    ]
    if mujoco_available():  # beyond the paper: the 3-D arm with dynamics (the optional mujoco extra)
        cases += [Case("mujoco_arm", "mujoco_arm", ("MTM", "MM", "MMT"), st["arm"], n, tr, **kw),
                  Case("mujoco_arm_h8", "mujoco_arm", ("MTM", "MM", "MMT"), st["arm"], n, tr, dim_h=8, **kw)]
    return {c.name: c for c in cases}


def mujoco_available() -> bool:
    """Whether the mujoco_arm cases can run here (``pip install '.[mujoco]'``)."""
    import importlib.util

    return importlib.util.find_spec("mujoco") is not None


def _fmt_s(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class Progress:
    """One line per evaluation: the case's step, its time left and the whole run's time left,
    from the measured member-steps per second."""

    def __init__(self, cases: list[Case], enabled: bool = True):
        self.work = {(c.name, c.tag): len(c.members) * c.steps for c in cases}
        self.done = {k: 0 for k in self.work}
        self.rate = None
        self.enabled = enabled
        self.t0 = time.time()

    def say(self, text: str) -> None:
        if self.enabled:
            print(f"[reproduce {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)

    def update(self, case: Case, step: int, rate: float | None, extra: str = "", label: str = "") -> None:
        self.done[(case.name, case.tag)] = len(case.members) * step
        if rate:
            self.rate = rate
        left_case = (case.steps - step) * len(case.members) / self.rate if self.rate else float("nan")
        left_all = sum(self.work[n] - self.done[n] for n in self.work) / self.rate if self.rate else float("nan")
        eta = "?" if not math.isfinite(left_all) else _fmt_s(left_all)
        self.say(f"{label or case.name}: step {step}/{case.steps} ({100 * step / max(case.steps, 1):.0f} %) {extra}"
                 f" | case left {'?' if not math.isfinite(left_case) else _fmt_s(left_case)}, run left {eta}")

    def finish(self, case: Case) -> None:
        self.done[(case.name, case.tag)] = self.work[(case.name, case.tag)]


def _collect(case: Case, seed: int, progress: Progress):
    """Datasets, probe grids, positions and the probe states MM visits, one per member."""
    datasets, grids, positions, visited, discards = [], [], [], [], []
    for r, k in case.members:
        signals.raise_if_requested()         # Ctrl-C while collecting: between two datasets
        w = make_world(case.world, seed + k)
        batch = Exploration(w, r, seed + k).collect(case.transitions)
        datasets.append(TransitionData.from_batch(batch))
        g, p = w.probe_grid()
        grids.append(g)
        positions.append(p)
        # Probe states the exploration can ever sense: MM never moves the room, so a probe state
        # that puts the sensor inside an object or a wall is never visited (all are under MTM/MMT).
        vis = w.sense(g, np.zeros((len(g), 2)))[1] if r == "MM" else np.ones(len(g), dtype=bool)
        visited.append(vis)
        discards.append(batch.discarded / max(batch.attempted, 1))
    progress.say(f"{case.name}/{case.tag}: collected {len(case.members)} x {case.transitions} transitions "
                 f"(discarded {np.mean(discards):.0%} of the pairs on average)")
    return datasets, np.stack(grids), np.stack(positions), np.stack(visited), discards


def run_case(case: Case, out: Path, seed: int, progress: Progress, device: str | None = None,
             resume: bool = True, threads: int | None = None) -> dict:
    """Train one case (resuming from its checkpoint when allowed) and write its result.
    ``threads``: torch CPU threads (None: the Trainer's one thread per process)."""
    cdir = out / case.name
    cdir.mkdir(parents=True, exist_ok=True)
    key = case.config_key(seed)
    label = f"{case.name}/{case.tag}"
    result_path = cdir / RESULT.format(case.tag)
    if resume and result_path.exists():
        done = json.loads(result_path.read_text())
        if done.get("config") == key:
            progress.say(f"{label}: already done ({result_path}), kept")
            progress.finish(case)
            return done
    t_start = time.time()
    datasets, grids, positions, visited, discards = _collect(case, seed, progress)
    collect_s = time.time() - t_start
    members = case.members
    decay = case.lr_decay_steps or max(1, case.steps)
    config = TrainConfig(max_steps=case.steps, lr_decay_steps=decay, dim_h=case.dim_h,
                         activation=case.activation, seed=seed, eval_every=case.eval_every,
                         status_every=10 ** 9)
    ckpt = cdir / CHECKPOINT.format(case.tag)
    meta_path = cdir / f"checkpoint_{case.tag}.json"
    trainer = None
    prior_s = 0.0
    if resume and ckpt.exists() and meta_path.exists() and json.loads(meta_path.read_text()).get("config") == key:
        trainer = Trainer.load(ckpt, device=device)
        apply_thread_policy(threads)
        prior_s = float(json.loads(meta_path.read_text()).get("train_s", 0.0))
        progress.say(f"{label}: resuming from step {trainer.step_count} ({ckpt})")
    if trainer is None:
        trainer = Trainer(config, datasets[0].motor_dim, datasets[0].sensation_dim, members=len(members),
                          seeds=[seed + k for _, k in members], device=device, threads=threads)
        trainer.fit_normalization(datasets)
    for r in case.regimes:
        truncate_history(cdir / f"{r}.csv", trainer.step_count + (0 if trainer.step_count == 0 else 1))
    histories = {r: History(cdir / f"{r}.csv", append=trainer.step_count > 0) for r in case.regimes}
    t_train = time.time()
    mark = {"t": t_train, "step": trainer.step_count}

    def evaluate(tr: Trainer, step: int, losses) -> list[dict]:
        qs = tr.evaluate(grids, positions)
        lrs = tr.lr()
        for i, (r, k) in enumerate(members):
            histories[r].log(step, k, losses[i], qs[i]["Q_p"], qs[i]["Q_h"], lrs[i])
        return qs

    def callback(tr: Trainer, step: int, losses) -> None:
        qs = evaluate(tr, step, losses)
        tr.save(ckpt)
        now = time.time()
        write_json(meta_path, {"config": key, "train_s": prior_s + now - t_train}, indent=None)
        rate = (step - mark["step"]) * len(members) / max(now - mark["t"], 1e-9)
        qtxt = " ".join(f"{r} {np.mean([q['Q_p'] for q, (rr, _) in zip(qs, members) if rr == r]):.4f}"
                        for r in case.regimes)
        progress.update(case, step, rate, f"Q_p {qtxt}", label)

    if trainer.step_count == 0:
        evaluate(trainer, 0, trainer.last_loss)
    remaining = case.steps - trainer.step_count
    if remaining > 0:
        trainer.train(datasets, n_steps=remaining, callback=callback, progress=False, eval_every=case.eval_every,
                      should_stop=signals.requested)
        signals.raise_if_requested()         # stopped between two steps: the last evaluation's checkpoint stays
    if trainer.step_count % case.eval_every:
        evaluate(trainer, trainer.step_count, trainer.last_loss)
    for h in histories.values():
        h.close()
    train_s = prior_s + time.time() - t_train
    h_final = trainer.encode(grids)
    h_final = h_final[None] if len(members) == 1 else h_final
    np.savez_compressed(cdir / FINAL.format(case.tag), grid=grids, positions=positions, h=h_final, visited=visited,
                        regimes=np.array([r for r, _ in members]), trials=np.array([k for _, k in members]))
    result = {"case": case.name, "world": case.world, "config": key, "device": str(trainer.device),
              "collect_s": round(collect_s, 1), "train_s": round(train_s, 1),
              "wall_s": round(time.time() - t_start + prior_s, 1), "steps_done": int(trainer.step_count),
              "torch_threads": torch.get_num_threads(), "regimes": {}}
    for r in case.regimes:
        idx = [i for i, (rr, _) in enumerate(members) if rr == r]
        qs = [dissimilarities(h_final[i], positions[i]) for i in idx]
        qv = [dissimilarities(h_final[i][visited[i]], positions[i][visited[i]])["Q_p"] for i in idx]
        result["regimes"][r] = {
            "Q_p_trials": [q["Q_p"] for q in qs], "Q_h_trials": [q["Q_h"] for q in qs],
            "loss_trials": [float(trainer.last_loss[i]) for i in idx],
            "Q_p_visited_trials": qv, "visited_fraction": [float(visited[i].mean()) for i in idx],
            "discarded_fraction": [discards[i] for i in idx],
            "stopped": int(sum(bool(trainer.stopped[i]) for i in idx)),
        }
    write_json(result_path, result, indent=1)
    for p in (ckpt, meta_path):
        if p.exists():
            p.unlink()
    progress.finish(case)
    progress.say(f"{label}: done in {_fmt_s(result['wall_s'])} (collect {_fmt_s(collect_s)}, "
                 f"train {_fmt_s(train_s)})")
    return result


# ------------------------------------------------------------------------------ statistics
def mann_whitney_less(x, y) -> float:
    """One-sided Mann-Whitney U p-value for 'x tends to be smaller than y' (exact for small samples)."""
    from scipy.stats import mannwhitneyu

    return float(mannwhitneyu(np.asarray(x, float), np.asarray(y, float), alternative="less", method="exact").pvalue)


HYPOTHESES = (("MM", "MTM"), ("MMT", "MM"))


def verdicts(results: dict[str, dict], alpha: float = 0.01) -> list[dict]:
    """Q_p(MM) < Q_p(MTM) and Q_p(MMT) < Q_p(MM) in each setup that ran all three regimes."""
    rows = []
    for name in ("discrete", "arm", "mujoco_arm", "mujoco_arm_h8"):
        res = results.get(name)
        if res is None or not all(r in res["regimes"] for r in ("MTM", "MM", "MMT")):
            continue
        for a, b in HYPOTHESES:
            qa, qb = res["regimes"][a]["Q_p_trials"], res["regimes"][b]["Q_p_trials"]
            p = mann_whitney_less(qa, qb)
            rows.append({"setup": name, "hypothesis": f"Q_p({a}) < Q_p({b})", "p": p, "n": (len(qa), len(qb)),
                         "ratio": float(np.mean(qa) / np.mean(qb)), "holds": p < alpha})
    return rows


def _ms(v, fmt=".4f") -> str:
    v = np.asarray(v, float)
    return f"{v.mean():{fmt}} ± {v.std():{fmt}}"


def results_markdown(cases: list[Case], results: dict[str, dict], mode: str, alpha: float = 0.01,
                     wall_s: float | None = None) -> str:
    # the threads each part trained with, as its result recorded (parts run in their own processes)
    threads = sorted({int(r["torch_threads"]) for r in results.values() if r.get("torch_threads")})
    threads_text = (f"{'/'.join(map(str, threads))} torch thread(s) per part" if threads
                    else f"{torch.get_num_threads()} torch thread(s)")
    lines = [f"# Reproduction results ({mode} schedule)", "",
             f"Machine: {platform.node() or '?'}, {platform.platform()}, {os.cpu_count()} CPU core(s) visible, "
             f"torch {torch.__version__} ({threads_text}), device "
             f"{next(iter(results.values()))['device'] if results else '?'}. "
             "The machine is shared: wall times include other users' load.", "",
             "Mean ± std over trials (every random parameter redrawn per trial). Q_p and Q_h: the paper's "
             "equations on the full regular probe grid. Beside them, not instead: Q_p on the probe states the "
             "exploration can visit (differs from Q_p only under MM on the arm, where objects make some "
             "probe states unreachable).", "",
             "| case | regime | trials | steps | final loss | Q_p | Q_h | Q_p (visited probes) | "
             "the paper's loss / Q_p / Q_h | time |", "|---|---|---|---|---|---|---|---|---|---|"]
    missing = []
    for c in cases:
        res = results.get(c.name)
        if res is None:
            missing.append(c.name)
            continue
        for r in c.regimes:
            if r not in res["regimes"]:
                missing.append(f"{c.name}/{r}")
                continue
            v = res["regimes"][r]
            paper = " / ".join(PAPER.get((c.name, r), ("—",) * 3))
            vis = _ms(v["Q_p_visited_trials"]) + (f" ({np.mean(v['visited_fraction']):.0%} visited)"
                                                  if np.mean(v["visited_fraction"]) < 1 else "")
            lines.append(f"| {c.name} | {r} | {len(v['Q_p_trials'])} | {res['steps_done']:,} | "
                         f"{_ms(v['loss_trials'], '.3g')} | {_ms(v['Q_p_trials'])} | {_ms(v['Q_h_trials'])} | "
                         f"{vis} | {paper} | {_fmt_s(res.get('parts', {}).get(r, res['wall_s']))} |")
    lines += ["", "Time per case (collection + training, the sum of its regimes' parts; with --jobs the parts "
              "run at the same time, so the run's wall time is shorter): " + ", ".join(
        f"{n} {_fmt_s(r['wall_s'])}" for n, r in results.items()) +
        f"; total {_fmt_s(sum(r['wall_s'] for r in results.values()))}.", ""]
    if wall_s is not None:
        h, m = divmod(int(round(wall_s / 60)), 60)
        lines += [f"Wall time of the run: {h}h{m:02d}m (this invocation, from its start to its last part; parts "
                  "finished by an earlier invocation are not in it).", ""]
    if not mujoco_available():
        lines += ["The mujoco_arm cases (the 3-D arm, beyond the paper) did not run: `pip install '.[mujoco]'`.", ""]
    if missing:
        lines += [f"**Missing (not run or not finished): {', '.join(missing)}.**", ""]
    lines += [f"## Hypotheses (one-sided Mann-Whitney U over the trials, significance level {alpha})", "",
              "| setup | hypothesis | trials | ratio of means | p | verdict |", "|---|---|---|---|---|---|"]
    vs = verdicts(results, alpha)
    for v in vs:
        lines.append(f"| {v['setup']} | {v['hypothesis']} | {v['n'][0]} vs {v['n'][1]} | {v['ratio']:.2f} | "
                     f"{v['p']:.2g} | {'holds' if v['holds'] else 'NOT shown'} |")
    if not vs:
        lines.append("| — | no setup ran all three regimes | | | | |")
    lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- figures
def _figure_tasks(cases: list[Case], results: dict[str, dict], out: Path, fig_dir: Path,
                  svg: bool = False) -> list[tuple]:
    """(figure kind, args, kwargs) for every figure of the finished parts (PNG; SVG beside it
    when asked: SVGs of dense scatter plots weigh megabytes, so they are not made by default)."""
    tasks = []
    for c in cases:
        if c.name not in results:
            continue
        cdir = out / c.name
        done = [r for r in c.regimes if r in results[c.name]["regimes"]]
        tasks.append(("plot_curves", ({r: cdir / f"{r}.csv" for r in done}, fig_dir / f"{c.name}_curves.png"),
                      {"title": f"{c.name}: mean ± std over {c.trials} trials", "svg": svg}))
        for r in done:
            tasks.append(("projection", (cdir / FINAL.format(r), fig_dir, c.name, r), {"svg": svg}))
    return tasks


def _projection_figure(final: Path, fig_dir: Path, name: str, regime: str, svg: bool = False) -> list[Path]:
    from ..plots import plot_paper_projection, plot_spread

    fin = np.load(final)
    q = dissimilarities(fin["h"][0], fin["positions"][0])
    files = [plot_paper_projection(fin["grid"][0], fin["h"][0], fin["positions"][0],
                                   fig_dir / f"{name}_projection_{regime}.png",
                                   title=f"{name} {regime}, trial 0: Q_p {q['Q_p']:.4f}, Q_h {q['Q_h']:.4f}", svg=svg)]
    if regime == "MMT":
        n = min(4, len(fin["h"]))
        files.append(plot_spread(list(fin["h"][:n]), list(fin["positions"][:n]),
                                 [f"trial {k}" for k in fin["trials"][:n]], fig_dir / f"{name}_spread_MMT.png",
                                 title=f"{name} MMT: several trials side by side (the paper's spread solutions)", svg=svg))
    return files


def _figure(task: tuple):
    from ..plots import plot_curves

    kind, args, kwargs = task
    return {"plot_curves": plot_curves, "projection": _projection_figure}[kind](*args, **kwargs)


def make_figures(cases: list[Case], results: dict[str, dict], out: Path, fig_dir: Path, jobs: int = 1,
                 svg: bool = False) -> None:
    """Every figure of the finished parts; with ``jobs`` > 1 in that many worker processes (each
    in its own session, like the training parts)."""
    tasks = _figure_tasks(cases, results, out, fig_dir, svg)
    if jobs <= 1:
        for t in tasks:
            _figure(t)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=ctx, initializer=os.setsid) as pool:
        list(pool.map(_figure, tasks))


# -------------------------------------------------------------------------------------- CLI
def merge_parts(parts: list[dict]) -> dict:
    """One case's result from its per-regime parts (times added: what the case cost)."""
    merged = dict(parts[0])
    merged["regimes"] = {r: v for p in parts for r, v in p["regimes"].items()}
    for k in ("collect_s", "train_s", "wall_s"):
        merged[k] = round(sum(p[k] for p in parts), 1)
    merged["parts"] = {"_".join(p["regimes"]): p["wall_s"] for p in parts}
    return merged


def _run_children(cases: list[Case], out: Path, mode: str, seed: int, trials: int | None, device: str | None,
                  resume: bool, jobs: int, threads: int, prog: Progress, scale: float = 1.0) -> None:
    """Run the cases in up to ``jobs`` child processes (one case each; each writes its own
    result.json, the parent then gathers them). A failed child fails the run, naming its case."""
    pending, running, failed = list(cases), {}, []
    try:
        _supervise(pending, running, failed, out, mode, seed, trials, device, resume, jobs, threads, scale)
    except signals.Interrupted:
        for proc in running.values():        # children have their own sessions: stop them here
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in running.values():
            proc.wait()
        raise
    if failed:
        raise RuntimeError(f"case(s) failed: {', '.join(failed)}")


def part_command(c: Case, out: Path, mode: str, seed: int, trials: int | None, device: str | None, resume: bool,
                 threads: int, scale: float) -> list[str]:
    """The command line of one part's child process: one part, in this process (``--jobs 1``:
    a child never starts children of its own), one torch thread unless asked otherwise."""
    cmd = [sys.executable, "-m", "sm_learner.experiment.reproduce", "--cases", c.name, "--part", c.tag,
           "--out", str(out), "--jobs", "1",
           "--seed", str(seed), "--summary", "none", "--threads", str(threads or 1)]
    cmd += {"paper": ["--paper"], "quick": ["--quick"]}.get(mode, [])
    cmd += (["--trials", str(trials)] if trials else []) + (["--device", device] if device else [])
    cmd += ([] if resume else ["--fresh"]) + ["--scale", repr(scale)]
    return cmd


def _supervise(pending, running, failed, out, mode, seed, trials, device, resume, jobs, threads, scale) -> None:
    import subprocess

    while pending or running:
        while pending and len(running) < jobs:
            c = pending.pop(0)
            cmd = part_command(c, out, mode, seed, trials, device, resume, threads, scale)
            # Its own session: on a shared machine with autogroup scheduling each part then gets
            # a process's share of the CPU, as the ROS nodes that launchers start do.
            with signals.spawn_blocked():    # a stop sent while the part imports waits for its handlers
                running[f"{c.name}/{c.tag}"] = subprocess.Popen(cmd, start_new_session=True)
        time.sleep(0.5)
        signals.raise_if_requested()
        for name, proc in list(running.items()):
            if proc.poll() is not None:
                del running[name]
                if proc.returncode != 0:
                    failed.append(f"{name} (exit {proc.returncode})")
                    if proc.returncode == 130:
                        raise signals.Interrupted(f"{name} was interrupted")


def run(case_names: list[str] | None = None, out: Path | str = "runs/reproduce", mode: str = "default",
        seed: int = 0, trials: int | None = None, device: str | None = None, resume: bool = True,
        progress: bool = True, figures: bool = True, jobs: int = 1, threads: int = 0,
        summary: bool = True, part: str | None = None, scale: float = 1.0, svg: bool = False,
        ray: str | None = None, gpus_per_part: float = 0.0) -> dict:
    """Run (or resume) the chosen cases; returns {case: result}. Writes results.md and figures
    (unless ``summary`` is false: a child of a parallel run leaves them to its parent)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = schedule(mode, trials, scale)
    names = case_names or list(table)
    unknown = [n for n in names if n not in table]
    if unknown:
        raise ValueError(f"cases={','.join(unknown)}: unknown (known: {', '.join(table)})")
    cases = [table[n] for n in names]
    if part:
        if len(cases) != 1 or part not in cases[0].regimes:
            raise ValueError(f"part={part}: needs one case that has this regime")
        units = [replace(cases[0], regimes=(part,))]
        jobs, ray = 1, None  # one part runs here, never in children of its own
    else:
        units = [u for c in cases for u in c.parts()]
    prog = Progress(units, progress)
    prog.say(f"{mode} schedule, cases {', '.join(names)}; output {out}"
             + (f"; parts as tasks on the Ray cluster {ray}" if ray else
                f"; {jobs} part(s) at a time in child processes" if jobs > 1 else ""))
    results = {}
    try:
        if ray:
            from .cluster import run_parts
            run_parts(units, out, seed, prog, device, resume, ray, gpus_per_part, cpus=jobs if ray == "local" else None)
        elif jobs > 1:
            _run_children(units, out, mode, seed, trials, device, resume, jobs, threads, prog, scale)
        for u in units:
            res = run_case(u, out, seed, prog, device, resume=True if (jobs > 1 or ray) else resume,
                           threads=threads or None)
            results.setdefault(u.name, []).append(res)
    finally:
        results = {n: merge_parts(rs) for n, rs in results.items()}
        if summary:
            write_atomic(out / "results.md", results_markdown(cases, results, mode,
                                                              wall_s=time.time() - prog.t0))
            if figures and results:
                prog.say("figures ...")
                make_figures(cases, results, out, out / "figures", jobs, svg)
    prog.say(f"done in {_fmt_s(time.time() - prog.t0)}; {out / 'results.md'}")
    return results


def default_jobs() -> int:
    """One process per core this process may run on (never oversubscribed: each trains with one thread)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def main(argv: list[str] | None = None) -> int:
    signals.install()  # SIGINT/SIGTERM: a request the loops check (sm_msgs_py/signals.py)
    ap = argparse.ArgumentParser(
        description="Reproduce the paper's experiments: discrete world and arm x MTM/MM/MMT, the RGB camera "
                    "(dim_H 25 and 3), SELU vs ReLU; 10 trials per case, batched; resumes when run again.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--cases", default="", help="comma list of cases (default all): " + ", ".join(schedule()))
    ap.add_argument("--paper", action="store_true", help="the paper's schedule: 2e6 steps, 3e6 transitions (GPU)")
    ap.add_argument("--quick", action="store_true", help="CI size: 2 trials, a few hundred steps")
    ap.add_argument("--trials", type=int, default=None, help="trials per case (default 10; quick: 2)")
    ap.add_argument("--scale", type=float, default=1.0, help="multiply every case's steps by this")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--device", default=None, help="torch device (default CUDA when present)")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    ap.add_argument("--fresh", action="store_true", help="ignore finished cases and checkpoints in --out")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--svg", action="store_true", help="also write each figure as SVG (large: megabytes each)")
    ap.add_argument("--jobs", type=int, default=default_jobs(),
                    help="parts run at a time, each in its own process (default: the CPU cores this process may use)")
    ap.add_argument("--summary", default="all", choices=("all", "none"), help=argparse.SUPPRESS)
    ap.add_argument("--part", default=None, help=argparse.SUPPRESS)   # one regime of one case (--jobs child)
    ap.add_argument("--out", default="runs/reproduce")
    ap.add_argument("--ray", default=None, metavar="ADDRESS",
                    help="run the parts as tasks on this Ray cluster (HEAD:6379), or 'local' to start one here "
                         "(needs pip install '.[cluster]')")
    ap.add_argument("--ray-gpus", type=float, default=0.0, help="GPUs per part on the Ray cluster (e.g. 0.5)")
    args = ap.parse_args(argv)
    if args.paper and args.quick:
        ap.error("--paper and --quick exclude each other")
    if not (math.isfinite(args.scale) and args.scale > 0):
        ap.error(f"--scale={args.scale}: must be a positive number")
    if args.jobs < 1:
        ap.error(f"--jobs={args.jobs}: must be at least 1")
    if args.trials is not None and args.trials < 2:
        ap.error(f"--trials={args.trials}: need at least 2 (the statistics compare trials)")
    if args.threads:
        torch.set_num_threads(args.threads)
    names = [n.strip() for n in args.cases.split(",") if n.strip()] or None
    mode = "paper" if args.paper else "quick" if args.quick else "default"
    try:
        run(names, args.out, mode, args.seed, args.trials, args.device, resume=not args.fresh,
            figures=not args.no_figures, jobs=args.jobs, threads=args.threads, summary=args.summary == "all",
            part=args.part, scale=args.scale, svg=args.svg, ray=args.ray, gpus_per_part=args.ray_gpus)
    except ValueError as exc:
        print(f"sm-reproduce: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"sm-reproduce: {exc}", file=sys.stderr)
        return 1
    except signals.Interrupted:
        print("sm-reproduce: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    if args.summary == "all":
        print((Path(args.out) / "results.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
