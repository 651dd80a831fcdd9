"""One part of ``sm-reproduce``: one regime of one case, its trials batched as one Trainer.

It collects every trial's dataset, trains (resuming from its checkpoint when the configuration
matches), evaluates every ``eval_every`` steps into ``<case>/<regime>.csv`` and writes
``result_<regime>.json`` (every trial's values: final, untrained, Q_h on the leading principal
components) and ``final_<regime>.npz``. :func:`load_result` is how anyone else reads it back."""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from sm_msgs_py import signals
from sm_sim import Exploration

from ...data import TransitionData
from ...history import ProbeHistory, read_history
from ...metrics import dissimilarities, principal_components, q_h
from ...run import Schedule, TrainRun
from ...trainer import Trainer
from ..outputs import write_json
from .cases import CHECKPOINT, FINAL, RESULT, Case


def fmt_s(s: float) -> str:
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
        eta = "?" if not math.isfinite(left_all) else fmt_s(left_all)
        self.say(f"{label or case.name}: step {step}/{case.steps} ({100 * step / max(case.steps, 1):.0f} %) {extra}"
                 f" | case left {'?' if not math.isfinite(left_case) else fmt_s(left_case)}, run left {eta}")

    def finish(self, case: Case) -> None:
        self.done[(case.name, case.tag)] = self.work[(case.name, case.tag)]


def collect(case: Case, seed: int, progress: Progress):
    """Datasets, probe grids, positions and the probe states MM visits, one per member."""
    datasets, grids, positions, visited, discards = [], [], [], [], []
    for r, k in case.members:
        signals.raise_if_requested()         # Ctrl-C while collecting: between two datasets
        w = case.make_world(seed + k)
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


def load_result(case: Case, out: Path, seed: int) -> dict | None:
    """A part's finished result when its configuration matches this case's, else None (absent,
    unreadable, or from another configuration: never reused then)."""
    path = out / case.name / RESULT.format(case.tag)
    try:
        done = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return done if done.get("config") == case.config_key(seed) else None


class _Evaluation(ProbeHistory):
    """The part's histories (one per regime, a trial's rows labelled by its trial number) and one
    progress line per evaluation after the first."""

    def __init__(self, case: Case, cdir: Path, grids, positions, progress: Progress):
        files = {cdir / f"{r}.csv": [(i, k) for i, (rr, k) in enumerate(case.members) if rr == r]
                 for r in case.regimes}
        super().__init__(files, grids, positions)
        self.case, self.progress = case, progress
        self.run: TrainRun | None = None

    def __call__(self, trainer: Trainer, step: int, losses) -> None:
        super().__call__(trainer, step, losses)
        if self.run is None or step == self.run.resumed_from or step == 0:
            return
        members = self.case.members
        qtxt = " ".join(f"{r} {np.mean([q['Q_p'] for q, (rr, _) in zip(self.last, members) if rr == r]):.4f}"
                        for r in self.case.regimes)
        self.progress.update(self.case, step, self.run.rate, f"Q_p {qtxt}", f"{self.case.name}/{self.case.tag}")


def _open_run(case: Case, datasets, evaluation: _Evaluation, seed: int, ckpt: Path, resume: bool, device,
              threads, progress: Progress) -> TrainRun:
    """The part's TrainRun: its checkpoint continued when it was written for this configuration."""
    label = f"{case.name}/{case.tag}"
    network = {"dim_h": case.dim_h, "activation": case.activation, "init": case.init, "seed": seed}
    run = TrainRun.open(Schedule(case.steps, case.eval_every, case.lr_decay_steps), network,
                        datasets[0].motor_dim, datasets[0].sensation_dim, datasets, members=len(case.members),
                        seeds=[seed + k for _, k in case.members], device=device, threads=threads, checkpoint=ckpt,
                        resume="if_matching" if resume else "never", identity=case.config_key(seed),
                        evaluation=evaluation, say=lambda text: progress.say(f"{label}: {text}"))
    evaluation.run = run
    return run


def run_case(case: Case, out: Path, seed: int, progress: Progress, device: str | None = None,
             resume: bool = True, threads: int | None = None) -> dict:
    """Train one part (resuming from its checkpoint when allowed) and write its result.
    ``threads``: torch CPU threads (None: the Trainer's one thread per process)."""
    cdir = out / case.name
    cdir.mkdir(parents=True, exist_ok=True)
    label = f"{case.name}/{case.tag}"
    if resume and (done := load_result(case, out, seed)) is not None:
        progress.say(f"{label}: already done ({cdir / RESULT.format(case.tag)}), kept")
        progress.finish(case)
        return done
    t_start, cpu_start = time.time(), time.process_time()
    datasets, grids, positions, visited, discards = collect(case, seed, progress)
    collect_s = time.time() - t_start
    ckpt = cdir / CHECKPOINT.format(case.tag)
    if not resume:
        ckpt.unlink(missing_ok=True)
    run = _open_run(case, datasets, _Evaluation(case, cdir, grids, positions, progress), seed, ckpt, resume,
                    device, threads, progress)
    try:
        run.run(datasets, should_stop=signals.requested)
        signals.raise_if_requested()         # stopped between two steps: the last evaluation's checkpoint stays
    finally:
        run.close()
    result = _result(case, run, seed, grids, positions, visited, discards, cdir,
                     collect_s=collect_s, wall_s=time.time() - t_start, cpu_s=time.process_time() - cpu_start)
    write_json(cdir / RESULT.format(case.tag), result, indent=1)
    ckpt.unlink(missing_ok=True)
    progress.finish(case)
    progress.say(f"{label}: done in {fmt_s(result['wall_s'])} (collect {fmt_s(collect_s)}, "
                 f"train {fmt_s(result['train_s'])})")
    return result


def _result(case: Case, run: TrainRun, seed: int, grids, positions, visited, discards, cdir: Path,
            collect_s: float, wall_s: float, cpu_s: float) -> dict:
    """The part's result file (and its final encodings, ``final_<tag>.npz``)."""
    trainer, members = run.trainer, case.members
    h_final = trainer.encode(grids)
    h_final = h_final[None] if len(members) == 1 else h_final
    np.savez_compressed(cdir / FINAL.format(case.tag), grid=grids, positions=positions, h=h_final, visited=visited,
                        regimes=np.array([r for r, _ in members]), trials=np.array([k for _, k in members]))
    return {"case": case.name, "world": case.world, "config": case.config_key(seed), "device": str(trainer.device),
            "collect_s": round(collect_s, 1), "train_s": round(run.train_s, 1),
            "wall_s": round(wall_s + run.prior_train_s, 1), "steps_done": int(trainer.step_count),
            # this process's CPU time (a resumed part: since its resume): what the part cost the
            # machine whatever else ran beside it
            "cpu_s": round(cpu_s, 1),
            "torch_threads": torch.get_num_threads(),
            "regimes": {r: regime_result(case, r, trainer, h_final, positions, visited, discards, cdir)
                        for r in case.regimes}}


def regime_result(case: Case, regime: str, trainer: Trainer, h_final, positions, visited, discards,
                  cdir: Path) -> dict:
    """Every trial's values of one regime: final Q_p, Q_h, loss; the untrained network's Q_p and
    Q_h (step 0 of the history: what an encoder gives before any learning); Q_h on the leading
    principal components of h (as many as p has dimensions) where dim_H is above the paper's 3."""
    idx = [i for i, (rr, _) in enumerate(case.members) if rr == regime]
    qs = [dissimilarities(h_final[i], positions[i]) for i in idx]
    hist = read_history(cdir / f"{regime}.csv")
    first = hist["step"] == 0
    untrained = {int(m): (qp, qh) for m, qp, qh in zip(hist["member"][first], hist["Q_p"][first], hist["Q_h"][first])}
    trials = [k for rr, k in case.members if rr == regime]
    out = {
        "Q_p_trials": [q["Q_p"] for q in qs], "Q_h_trials": [q["Q_h"] for q in qs],
        "loss_trials": [float(trainer.last_loss[i]) for i in idx],
        "Q_p_untrained_trials": [float(untrained.get(k, (np.nan, np.nan))[0]) for k in trials],
        "Q_h_untrained_trials": [float(untrained.get(k, (np.nan, np.nan))[1]) for k in trials],
        "Q_p_visited_trials": [dissimilarities(h_final[i][visited[i]], positions[i][visited[i]])["Q_p"] for i in idx],
        "visited_fraction": [float(visited[i].mean()) for i in idx],
        "discarded_fraction": [discards[i] for i in idx],
        "stopped": int(sum(bool(trainer.stopped[i]) for i in idx)),
    }
    dim_p = positions.shape[-1]
    if h_final.shape[-1] > max(3, dim_p):   # the cases beyond the paper's dim_H 3 (25, 8)
        out["Q_h_pc_trials"] = [q_h(principal_components(h_final[i], dim_p), positions[i]) for i in idx]
    return out
