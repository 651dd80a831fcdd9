"""One training run, whoever feeds it: the learner node, sm-replay and a reproduce part.

What the three drivers used to restate each in its own way lives here once: the schedule
(``lr_decay_steps`` 0 means the whole run), one resume policy, the evaluation cadence (the first
step of this process -- 0, or the step a checkpoint resumes at --, every ``eval_every`` steps,
and the last step), a checkpoint after every evaluation and at the end (the run's identity and
its training seconds inside it), and the training rate. The drivers differ only in where the
transitions come from and in what an evaluation writes (an :class:`Evaluation`).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Literal, Protocol, Sequence

import numpy as np

from .checkpoint import load_checkpoint_with_run, save_checkpoint
from .device import apply_thread_policy
from .errors import CheckpointError
from .trainer import TrainConfig, Trainer

# what a checkpoint must share with the run that continues it (its network and its draws)
IDENTITY_KEYS = ("batch_size", "dim_h", "activation", "init", "seed", "lr_start", "lr_end", "stop_loss")

# never: a fresh run. required: the checkpoint must exist and match (an error otherwise).
# if_present: continue a matching checkpoint, warn and start fresh when there is none, refuse one
# that does not match. if_matching: continue a matching checkpoint, else start fresh (a cache).
ResumePolicy = Literal["never", "required", "if_present", "if_matching"]


@dataclass(frozen=True)
class Schedule:
    """How long a run trains and how often it is evaluated."""
    steps: int
    eval_every: int
    lr_decay_steps: int = 0     # 0: the decay spans the whole run (the learner node's rule, everywhere)

    def __post_init__(self) -> None:
        for name, low in (("steps", 1), ("eval_every", 1), ("lr_decay_steps", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"{name}={value!r}: expected an integer >= {low}")

    @property
    def decay_steps(self) -> int:
        return int(self.lr_decay_steps) or max(1, int(self.steps))

    @property
    def explicit_decay(self) -> bool:
        return self.lr_decay_steps > 0

    def config(self, **network: Any) -> TrainConfig:
        """The TrainConfig of this schedule and a network (batch_size, dim_h, activation, ...)."""
        return TrainConfig(max_steps=int(self.steps), lr_decay_steps=self.decay_steps,
                           eval_every=int(self.eval_every), **network)


class Evaluation(Protocol):
    """What a driver records at an evaluation step (histories, published encodings)."""

    def open(self, resumed_from: int | None) -> None:
        """Before the first evaluation; ``resumed_from``: the checkpoint's step (its rows are logged again)."""

    def __call__(self, trainer: Trainer, step: int, losses: np.ndarray) -> None:
        """Evaluate ``trainer`` at ``step`` and record it."""

    def close(self) -> None:
        """After the last evaluation, or when the run stops."""


def conflicts(trainer: Trainer, want: TrainConfig, members: int, motor_dim: int, sensation_dim: int,
              explicit_decay: bool) -> list[str]:
    """Why ``trainer`` (from a checkpoint) cannot be continued as this run; [] when it can."""
    have, wanted = trainer.config.to_dict(), want.to_dict()
    why = [f"{k}: checkpoint {have[k]!r}, requested {wanted[k]!r}" for k in IDENTITY_KEYS if have[k] != wanted[k]]
    if trainer.members != members:
        why.append(f"members: checkpoint {trainer.members}, requested {members}")
    if (trainer.motor_dim, trainer.sensation_dim) != (motor_dim, sensation_dim):
        why.append(f"motor/sensation size: checkpoint {trainer.motor_dim}/{trainer.sensation_dim}, "
                   f"data {motor_dim}/{sensation_dim}")
    if explicit_decay and have["lr_decay_steps"] != wanted["lr_decay_steps"]:
        why.append(f"lr_decay_steps: checkpoint {have['lr_decay_steps']}, requested {wanted['lr_decay_steps']}")
    return why


class TrainRun:
    """A Trainer on a schedule: evaluated, checkpointed and timed the same way by every driver."""

    def __init__(self, trainer: Trainer, schedule: Schedule, evaluation: Evaluation | None = None,
                 checkpoint: Path | None = None, identity: dict | None = None, resumed_from: int | None = None,
                 prior_train_s: float = 0.0):
        self.trainer, self.schedule, self.evaluation = trainer, schedule, evaluation
        self.checkpoint = Path(checkpoint) if checkpoint else None
        self.identity = identity
        self.resumed_from = resumed_from
        self.prior_train_s = float(prior_train_s)
        self.last_eval_step: int | None = None
        self.last_checkpoint_step: int | None = resumed_from
        self._t0 = time.time()
        self._step0 = trainer.step_count
        self._opened = False

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, schedule: Schedule, network: dict[str, Any], motor_dim: int, sensation_dim: int,
             normalise_on: Any, *, members: int = 1, seeds: Sequence[int] | None = None, device: Any = None,
             threads: int | None = None, checkpoint: Path | str | None = None, resume: ResumePolicy = "never",
             identity: dict | None = None, evaluation: Evaluation | None = None,
             say: Callable[[str], None] = print, warn: Callable[[str], None] | None = None) -> "TrainRun":
        """A fresh run, or the checkpoint's continued as ``resume`` allows. ``normalise_on``: what a
        fresh Trainer fits its normalisation on (a resumed one keeps the checkpoint's). ``identity``:
        anything else the checkpoint must have been written for (a reproduce part's configuration)."""
        warn = warn or say
        config = schedule.config(**network)
        ckpt = Path(checkpoint) if checkpoint else None
        resumed = cls._resumed(ckpt, resume, schedule, config, members, motor_dim, sensation_dim, identity,
                               device, threads, say, warn)
        if resumed is not None:
            trainer, meta = resumed
            run = cls(trainer, schedule, evaluation, ckpt, identity, trainer.step_count,
                      float(meta.get("train_s", 0.0)))
            say(f"resumed from {ckpt} at step {trainer.step_count} (continuing to {schedule.steps}, "
                f"lr decay over {trainer.config.lr_decay_steps})")
        else:
            trainer = Trainer(config, motor_dim, sensation_dim, members=members, seeds=seeds, device=device,
                              threads=threads)
            trainer.fit_normalization(normalise_on)
            run = cls(trainer, schedule, evaluation, ckpt, identity)
        return run

    @staticmethod
    def _resumed(ckpt, resume, schedule, config, members, motor_dim, sensation_dim, identity, device, threads,
                 say, warn) -> tuple[Trainer, dict] | None:
        """The checkpoint's Trainer and run record when the policy continues it, else None."""
        if resume == "never" or ckpt is None:
            return None
        if not ckpt.exists():
            if resume == "required":
                raise CheckpointError(f"resume was asked for but {ckpt} does not exist "
                                      "(a resume never silently trains from scratch)")
            if resume == "if_present":
                warn(f"resume: {ckpt} does not exist, starting from step 0")
            return None
        trainer, meta = load_checkpoint_with_run(ckpt, device=device)
        if threads is not None:
            apply_thread_policy(threads)      # the driver's threads, not the Trainer's default
        why = conflicts(trainer, config, members, motor_dim, sensation_dim, schedule.explicit_decay)
        if identity is not None and meta.get("identity") != json.loads(json.dumps(identity)):
            why.append("it was written for another configuration")
        if why:
            if resume == "if_matching":
                say(f"{ckpt} belongs to another run ({'; '.join(why)}): starting from step 0")
                return None
            raise CheckpointError(f"{ckpt} belongs to another run ({'; '.join(why)}); "
                                  "use another output or do not resume")
        if trainer.config.lr_decay_steps != config.lr_decay_steps:
            warn(f"the run's length changed since {ckpt} was written: keeping its lr_decay_steps="
                 f"{trainer.config.lr_decay_steps} (the schedule of the run being continued)")
        trainer.config.max_steps = int(schedule.steps)      # this run's length wins
        trainer.config.eval_every = int(schedule.eval_every)
        return trainer, meta

    # ------------------------------------------------------------------ driving
    @property
    def step(self) -> int:
        return self.trainer.step_count

    @property
    def done(self) -> bool:
        return self.step >= self.schedule.steps or bool(self.trainer.stopped.all())

    @property
    def train_s(self) -> float:
        """Training seconds of the whole run (earlier processes' included)."""
        return self.prior_train_s + time.time() - self._t0

    @property
    def rate(self) -> float:
        """Member-steps per second in this process."""
        return (self.step - self._step0) * self.trainer.members / max(time.time() - self._t0, 1e-9)

    def begin(self) -> None:
        """Open the evaluation and evaluate the first step (the untrained network, or the
        checkpoint's step again: the rows a resumed run drops and logs anew)."""
        if self.evaluation is not None:
            self.evaluation.open(self.resumed_from)
        self._opened = True
        self._t0, self._step0 = time.time(), self.step
        self.evaluate()

    def run(self, data: Any, should_stop: Callable[[], bool] | None = None) -> None:
        """Train to the schedule's end (or until every member stopped, or ``should_stop()``),
        evaluating and checkpointing every ``eval_every`` steps; then :meth:`finish` unless stopped."""
        if not self._opened:
            self.begin()
        remaining = self.schedule.steps - self.step
        if remaining > 0:
            self.trainer.train(data, n_steps=remaining, callback=lambda tr, st, losses: self._at_eval(losses),
                               progress=False, eval_every=self.schedule.eval_every, should_stop=should_stop)
        if should_stop is None or not should_stop():
            self.finish()

    def advance(self, data: Any, at_most: int) -> int:
        """Train at most ``at_most`` steps, never past the next evaluation (a live source grows
        between calls); returns the steps taken (0: nothing left, or the Trainer's own limit)."""
        if not self._opened:
            self.begin()
        every, step = self.schedule.eval_every, self.step
        n = min(int(at_most), every - step % every, self.schedule.steps - step)
        if n <= 0:
            return 0
        losses = self.trainer.train(data, n_steps=n, progress=False)
        if self.step % every == 0 and self.step != step:
            self._at_eval(losses)
        return self.step - step

    def finish(self) -> None:
        """The last step's evaluation and checkpoint (when not already done at this step)."""
        if self.last_eval_step != self.step:
            self.evaluate()
        self.save()

    def close(self) -> None:
        if self.evaluation is not None and self._opened:
            self.evaluation.close()
        self._opened = False

    # ------------------------------------------------------------------ evaluations and checkpoints
    def evaluate(self, losses: np.ndarray | None = None) -> None:
        """Record this step; ``losses``: the step's own (NaN for a stopped member), else the last ones."""
        losses = self.trainer.last_loss if losses is None else losses
        if self.evaluation is not None:
            self.evaluation(self.trainer, self.step, np.asarray(losses, dtype=np.float64).reshape(-1))
        self.last_eval_step = self.step

    def save(self) -> None:
        """Checkpoint the current step (atomic: an interruption never damages the previous one)."""
        if self.checkpoint is None or self.step == 0 or self.last_checkpoint_step == self.step:
            return
        run = {"identity": self.identity, "train_s": self.train_s}
        save_checkpoint(self.trainer, self.checkpoint, run=json.loads(json.dumps(run)))
        self.last_checkpoint_step = self.step

    def _at_eval(self, losses: np.ndarray) -> None:
        self.evaluate(losses)
        self.save()
