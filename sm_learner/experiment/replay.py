"""Offline replay: train the learner on the transitions recorded in one or more MCAP bags.

``sm-replay BAG [BAG ...] --out DIR --steps N`` (or :func:`replay`) reads every
``/sm/transitions`` message of the bags (file order, bags in the order given), decodes it with
the contract codecs, concatenates the rows into one :class:`~sm_learner.data.TransitionData`
and trains it with the same :class:`~sm_learner.trainer.Trainer` code path and the same
:class:`~sm_learner.trainer.TrainConfig` semantics as the online learner node
(``lr_decay_steps`` 0 means all of ``steps``).

Differences from the online node, on purpose:

* the normalisation is fitted on the whole dataset (offline every transition is known before
  the first step); the node fixes it from its warm-up sample (the first ``warmup`` transitions);
* the data set does not grow: each mini-batch is drawn uniformly over all transitions.

When the bags hold the probe grid (``/sm/probe/motor``) and its ground-truth positions
(``/sm/probe/position``), Q_p and Q_h are computed every ``eval_every`` steps. That is the
experimenter's evaluation: the learner never trains on ground truth (no ground-truth topic
reaches the training data). Outputs in ``out_dir``: ``metrics.csv`` (:mod:`sm_learner.history`
format), ``curves.png``, ``projection.png`` (probe grid only), ``checkpoint.pt`` (every
``eval_every`` steps and at the end; ``resume=True`` continues from it) and
``replay_summary.json``.

A malformed message is skipped and counted (a warning names the bag, the message and the
field); a damaged bag contributes its intact prefix and the damage is reported.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from sm_msgs_py import signals
from sm_msgs_py.bag import BagDamagedWarning
from sm_msgs_py.errors import ContractError

from ..data import TransitionData
from ..errors import CheckpointError, LearnerDataError, TrainingDivergedError
from ..history import ProbeHistory
from ..run import Schedule, TrainRun
from ..trainer import Trainer
from .outputs import write_json
from .replay_bags import BagContents, ReplayError, ReplayWarning, _warn, load_bags, load_robot_bags

__all__ = ["BagContents", "ReplayError", "ReplayWarning", "load_bags", "main", "replay"]

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.csv"
SUMMARY = "replay_summary.json"
CURVES = "curves.png"
PROJECTION = "projection.png"
MAX_LISTED_SKIPS = 200          # skipped messages listed one by one in the summary (all are counted)


def _fingerprint(data: TransitionData) -> str:
    h = hashlib.sha256()
    for a in data.arrays():
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


# ------------------------------------------------------------------------------------ outputs
def _clean(x):
    """JSON-safe: numpy scalars/arrays to Python, NaN/inf to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    return x


def _write_json(path: Path, obj: dict) -> None:
    write_json(path, _clean(obj), indent=2, sort_keys=True, allow_nan=False)


def _stats(values: Sequence[float]) -> tuple[float, float]:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return (float(v.mean()), float(v.std())) if v.size else (float("nan"), float("nan"))


# ------------------------------------------------------------------------------------ replay
@dataclass(frozen=True)
class ReplayOptions:
    """One offline replay, as sm-replay's flags give it (``replay()`` takes the same as keywords)."""
    steps: int
    seed: int = 0
    dim_h: int = 3
    activation: str = "selu"
    batch_size: int = 100
    eval_every: int = 250
    lr_decay_steps: int = 0      # 0: the whole run
    members: int = 1
    device: Any = None
    resume: bool = False
    progress: bool = True
    plots: bool = True
    threads: Optional[int] = None
    robot: Any = None            # a robot config: pair the bags' raw robot topics

    def __post_init__(self) -> None:
        for name, low in (("steps", 1), ("members", 1), ("eval_every", 1), ("batch_size", 1), ("dim_h", 1),
                          ("lr_decay_steps", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"{name}={value!r}: expected an integer >= {low}")

    @property
    def schedule(self) -> Schedule:
        return Schedule(int(self.steps), int(self.eval_every), int(self.lr_decay_steps))

    @property
    def network(self) -> dict:
        return {"batch_size": int(self.batch_size), "dim_h": int(self.dim_h), "activation": str(self.activation),
                "seed": int(self.seed)}


def replay(bag_paths, out_dir, steps: int, **options: Any) -> dict:
    """Train offline on the bags' transitions; returns the summary also written to
    ``out_dir/replay_summary.json``. ``options``: the fields of :class:`ReplayOptions`. See the
    module docstring and docs/replay.md. With ``robot`` (a robot config file), the transitions are
    paired from the bags' raw robot topics."""
    opts = ReplayOptions(steps, **options)
    if opts.threads:
        import torch
        torch.set_num_threads(int(opts.threads))
    t_start = time.time()
    bag_paths = [bag_paths] if isinstance(bag_paths, (str, os.PathLike)) else list(bag_paths)
    contents = load_robot_bags(bag_paths, opts.robot) if opts.robot else load_bags(bag_paths)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fingerprint = _fingerprint(contents.data)
    run = _open_run(contents, out, opts, fingerprint)
    say = _say if opts.progress else (lambda text: None)
    say(f"{len(contents.data)} transitions from {len(contents.bags)} bag(s) ({contents.skipped_count} message(s) "
        f"skipped{', damaged: ' + ', '.join(d['path'] for d in contents.damage) if contents.damage else ''}); "
        f"{'resuming at step ' + str(run.resumed_from) if run.resumed_from is not None else 'training'} to step "
        f"{opts.steps}, {opts.members} member(s), seed {opts.seed}, on {run.trainer.device}")
    interrupted, error = False, ""
    try:
        run.begin()
        run.run([contents.data] * opts.members, should_stop=signals.requested)
        if signals.requested():  # the loop ended between two steps: keep the last periodic checkpoint
            raise signals.Interrupted("stopped")
    except signals.Interrupted:
        interrupted, error = True, "interrupted"   # --resume continues it (as an uninterrupted run)
    except TrainingDivergedError as exc:
        error = f"TrainingDivergedError: {exc}"
        raise
    finally:
        run.close()
        summary = _clean(_summary(contents, run, opts, interrupted, error, fingerprint, out, time.time() - t_start))
        _write_json(out / SUMMARY, summary)
    if opts.plots and not interrupted:
        _plot(run, contents, out, summary)
        _write_json(out / SUMMARY, summary)
    return summary


def _say(text: str) -> None:
    try:
        from tqdm import tqdm
        tqdm.write(f"[sm-replay] {text}", file=sys.stderr)
    except ImportError:  # pragma: no cover
        print(f"[sm-replay] {text}", file=sys.stderr, flush=True)


class _Progress(ProbeHistory):
    """The replay's history, and one progress line per evaluation."""

    def __init__(self, path: Path, contents: BagContents, opts: ReplayOptions):
        grid, pos = (contents.probe_motor, contents.probe_position) if contents.can_evaluate else (None, None)
        super().__init__({path: [(k, k) for k in range(opts.members)]}, grid, pos)
        self.opts = opts

    def __call__(self, trainer: Trainer, step: int, losses) -> None:
        super().__call__(trainer, step, losses)
        if not self.opts.progress:
            return
        text = f"step {step}/{self.opts.steps} loss {np.nanmean(losses) if np.isfinite(losses).any() else float('nan'):.4g}"
        if self.last is not None:
            text += f" Q_p {np.mean([q['Q_p'] for q in self.last]):.4f} Q_h {np.mean([q['Q_h'] for q in self.last]):.4f}"
        _say(text)


def _open_run(contents: BagContents, out: Path, opts: ReplayOptions, fingerprint: str) -> TrainRun:
    """The replay's TrainRun: a fresh one normalised on every transition (offline every one is
    known; the online node: its warm-up sample), or --resume's continuation of ``checkpoint.pt``."""
    data, ckpt = contents.data, out / CHECKPOINT
    try:
        run = TrainRun.open(opts.schedule, opts.network, data.motor_dim, data.sensation_dim, [data] * opts.members,
                            members=opts.members, device=opts.device, checkpoint=ckpt,
                            resume="if_present" if opts.resume else "never", evaluation=_Progress(out / METRICS, contents, opts),
                            say=log.info, warn=_warn)
    except CheckpointError as exc:
        raise CheckpointError(str(exc).replace("use another output", "use another --out").replace(
            "do not resume", "drop --resume")) from None
    if run.resumed_from is not None and (out / SUMMARY).exists():
        try:
            previous = json.loads((out / SUMMARY).read_text()).get("data_sha256")
        except (OSError, ValueError):
            previous = None
        if previous and previous != fingerprint:
            _warn(f"{ckpt} was trained on other transitions than these bags hold: "
                  "the resumed run is not a continuation of the same experiment")
    return run


def _plot(run: TrainRun, contents: BagContents, out: Path, summary: dict) -> None:
    from ..plots import plot_curves, plot_projection
    members = run.trainer.members
    plot_curves(out / METRICS, out / CURVES, title=f"replay of {len(contents.data)} transitions, {members} member(s)")
    summary["files"]["curves"] = str(out / CURVES)
    if contents.can_evaluate:
        h = run.trainer.encode(contents.probe_motor)
        h = h if members == 1 else h[0]
        plot_projection(h, contents.probe_position, out / PROJECTION,
                        title=f"step {run.step}" + (" (member 0)" if members > 1 else ""))
        summary["files"]["projection"] = str(out / PROJECTION)


def _summary(contents: BagContents, run: TrainRun, opts: ReplayOptions, interrupted: bool, error: str,
             fingerprint: str, out: Path, wall_s: float) -> dict:
    trainer, steps, members, seed, resumed_from = run.trainer, opts.steps, opts.members, opts.seed, run.resumed_from
    qs = run.evaluation.last if run.last_eval_step is not None else None
    losses = np.asarray(trainer.last_loss, dtype=np.float64).reshape(-1)
    q = {}
    for key in ("Q_p", "Q_h"):
        vals = [d[key] for d in qs] if qs else []
        mean, std = _stats(vals) if vals else (float("nan"), float("nan"))
        q[key], q[f"{key}_std"], q[f"{key}_members"] = mean, std, vals
    loss_mean, loss_std = _stats(losses)
    files = {"metrics": str(out / METRICS), "checkpoint": str(out / CHECKPOINT), "summary": str(out / SUMMARY)}
    return {
        "final_step": int(trainer.step_count),
        "steps": steps,
        "eval_step": run.last_eval_step,
        "checkpoint_step": run.last_checkpoint_step,
        "resumed_from_step": resumed_from,
        "interrupted": interrupted,
        "error": error,
        "loss": loss_mean,
        "loss_std": loss_std,
        "loss_members": losses.tolist(),
        **q,
        "evaluated": contents.can_evaluate,
        "transitions": len(contents.data),
        "motor_dim": contents.data.motor_dim,
        "sensation_dim": contents.data.sensation_dim,
        "sizes_from": contents.sizes_from,
        "data_sha256": fingerprint,
        "normalization": f"fitted on all {len(contents.data)} transitions"
                         if resumed_from is None else "from the checkpoint (fitted on all transitions at step 0)",
        "skipped_messages": contents.skipped_count,
        "skipped": contents.skipped[:MAX_LISTED_SKIPS],
        "bags": contents.bags,
        "damage": contents.damage,
        "world": contents.world.to_dict() if contents.world is not None else None,
        "probe_size": int(contents.probe_motor.shape[0]) if contents.can_evaluate else 0,
        "config": trainer.config.to_dict(),
        "seed": seed,
        "seeds": list(trainer.seeds),
        "members": members,
        "device": str(trainer.device),
        "stopped_members": int(np.sum(trainer.stopped)),
        "wall_s": wall_s,
        "files": files,
    }


# ------------------------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sm-replay", description="Train the sensorimotor learner offline on recorded MCAP bags "
        "(same Trainer and TrainConfig as the online learner node; see docs/replay.md).")
    p.add_argument("bags", nargs="+", metavar="BAG", help="MCAP bag file(s) or rosbag2 bag folder(s)")
    p.add_argument("--out", required=True, help="output folder (metrics.csv, PNGs, checkpoint.pt, replay_summary.json)")
    p.add_argument("--steps", type=int, default=10000, help="training steps in all (default 10000; the paper: 2e6)")
    p.add_argument("--seed", type=int, default=0, help="seed of member 0 (members get seed..seed+K-1)")
    p.add_argument("--dim-h", type=int, default=3, help="size of the motor encoding h")
    p.add_argument("--activation", default="selu", choices=("selu", "relu"))
    p.add_argument("--batch-size", type=int, default=100)
    p.add_argument("--lr-decay-steps", type=int, default=0, help="linear LR decay length (0: all of --steps)")
    p.add_argument("--members", type=int, default=1, help="independent networks trained in one batched computation")
    p.add_argument("--eval-every", type=int, default=250, help="steps between evaluations and checkpoints")
    p.add_argument("--device", default=None, help="torch device (default: CUDA when present, else CPU)")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt if it exists")
    p.add_argument("--no-plots", action="store_true", help="skip curves.png and projection.png")
    p.add_argument("--quiet", action="store_true", help="no progress bar or status lines")
    p.add_argument("--robot", metavar="FILE", help="robot config YAML: pair the bags' raw robot topics (command, "
                   "joint states, sensation, optional ground truth) into transitions, as the live bridge does; "
                   "with segmentation: stillness each rest of the arm is a sample and no command topic is needed")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    signals.install()  # SIGINT/SIGTERM: a request the loops check (sm_msgs_py/signals.py)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="[sm-replay] %(levelname)s %(message)s")
    # Both are logged already: one line per problem is enough.
    warnings.simplefilter("ignore", ReplayWarning)
    warnings.simplefilter("ignore", BagDamagedWarning)
    try:
        s = replay(args.bags, args.out, args.steps, seed=args.seed, dim_h=args.dim_h, activation=args.activation,
                   batch_size=args.batch_size, eval_every=args.eval_every, lr_decay_steps=args.lr_decay_steps,
                   members=args.members, device=args.device, resume=args.resume, progress=not args.quiet,
                   plots=not args.no_plots, threads=args.threads or None, robot=args.robot)
    except (FileNotFoundError, ReplayError, CheckpointError, LearnerDataError, ContractError, ValueError) as exc:
        print(f"sm-replay: error: {exc}", file=sys.stderr)
        return 2
    except TrainingDivergedError as exc:
        print(f"sm-replay: training diverged: {exc}", file=sys.stderr)
        return 1
    except signals.Interrupted:
        print("sm-replay: interrupted while reading the bags; nothing was trained or written", file=sys.stderr)
        return 130

    def fmt(x):
        return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.4g}"

    q = ""
    if s["evaluated"]:
        for key in ("Q_p", "Q_h"):
            q += f" {key} {fmt(s[key])}" + (f" ± {fmt(s[key + '_std'])}" if s["members"] > 1 else "")
    print(f"step {s['final_step']} loss {fmt(s['loss'])}{q} | {s['transitions']} transitions, "
          f"{s['skipped_messages']} skipped, {len(s['damage'])} damaged bag(s) -> {s['files']['summary']}")
    if s["interrupted"]:
        print(f"interrupted: checkpoint at step {s['checkpoint_step']} (continue with --resume)", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
