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
from ...device import apply_thread_policy
from ...history import History, read_history, truncate_history
from ...metrics import dissimilarities, principal_components, q_h
from ...trainer import TrainConfig, Trainer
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


def _trainer(case: Case, datasets, seed: int, ckpt: Path, meta: Path, key: dict, device, threads, progress):
    """The part's Trainer: resumed from its checkpoint when that was written for this key."""
    label = f"{case.name}/{case.tag}"
    if ckpt.exists() and meta.exists() and json.loads(meta.read_text()).get("config") == key:
        trainer = Trainer.load(ckpt, device=device)
        apply_thread_policy(threads)
        progress.say(f"{label}: resuming from step {trainer.step_count} ({ckpt})")
        return trainer, float(json.loads(meta.read_text()).get("train_s", 0.0))
    config = TrainConfig(max_steps=case.steps, lr_decay_steps=case.lr_decay_steps or max(1, case.steps),
                         dim_h=case.dim_h, activation=case.activation, init=case.init, seed=seed,
                         eval_every=case.eval_every, status_every=10 ** 9)
    trainer = Trainer(config, datasets[0].motor_dim, datasets[0].sensation_dim, members=len(case.members),
                      seeds=[seed + k for _, k in case.members], device=device, threads=threads)
    trainer.fit_normalization(datasets)
    return trainer, 0.0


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
    key = case.config_key(seed)
    t_start, cpu_start = time.time(), time.process_time()
    datasets, grids, positions, visited, discards = collect(case, seed, progress)
    collect_s = time.time() - t_start
    members = case.members
    ckpt, meta = cdir / CHECKPOINT.format(case.tag), cdir / f"checkpoint_{case.tag}.json"
    if not resume:
        for stale in (ckpt, meta):
            stale.unlink(missing_ok=True)
    trainer, prior_s = _trainer(case, datasets, seed, ckpt, meta, key, device, threads, progress)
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
        write_json(meta, {"config": key, "train_s": prior_s + now - t_train}, indent=None)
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
              # this process's CPU time (a resumed part: since its resume): what the part cost the
              # machine whatever else ran beside it
              "cpu_s": round(time.process_time() - cpu_start, 1),
              "torch_threads": torch.get_num_threads(),
              "regimes": {r: regime_result(case, r, trainer, h_final, positions, visited, discards, cdir)
                          for r in case.regimes}}
    write_json(cdir / RESULT.format(case.tag), result, indent=1)
    for p in (ckpt, meta):
        p.unlink(missing_ok=True)
    progress.finish(case)
    progress.say(f"{label}: done in {fmt_s(result['wall_s'])} (collect {fmt_s(collect_s)}, train {fmt_s(train_s)})")
    return result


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
