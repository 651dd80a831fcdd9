"""Metrics history: one CSV row per (step, member), appended and flushed."""
from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import numpy as np

COLUMNS = ("step", "member", "loss", "Q_p", "Q_h", "lr", "wall_s")


class History:
    """Append-only CSV log.  ``log(step, member, loss, Q_p=None, Q_h=None, lr=None)``;
    missing values are written empty and read back as NaN."""

    def __init__(self, path, append: bool = True):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not (append and self.path.exists() and self.path.stat().st_size > 0)
        self._f = open(self.path, "w" if new else "a", newline="")
        self._w = csv.writer(self._f)
        if new:
            self._w.writerow(COLUMNS)
            self._f.flush()
        self._t0 = time.time()

    def log(self, step: int, member: int, loss, Q_p=None, Q_h=None, lr=None, wall_s: float | None = None) -> None:
        """One row; ``wall_s`` defaults to the seconds since this history was opened."""
        def fmt(x):
            return "" if x is None or (isinstance(x, float) and math.isnan(x)) else repr(float(x))
        wall = time.time() - self._t0 if wall_s is None else float(wall_s)
        self._w.writerow([int(step), int(member), fmt(loss), fmt(Q_p), fmt(Q_h), fmt(lr), f"{wall:.3f}"])
        self._f.flush()

    def log_trainer(self, trainer, step: int, losses, motor_grid=None, positions=None) -> list:
        """Log every member of ``trainer`` (with Q_p/Q_h if a probe grid is given)."""
        qs = trainer.evaluate(motor_grid, positions) if motor_grid is not None else [{}] * trainer.members
        lrs = trainer.lr()
        for k in range(trainer.members):
            self.log(step, k, losses[k], qs[k].get("Q_p"), qs[k].get("Q_h"), lrs[k])
        return qs

    def callback(self, motor_grid=None, positions=None):
        """A ``Trainer.train`` callback that logs to this history."""
        return lambda trainer, step, losses: self.log_trainer(trainer, step, losses, motor_grid, positions)

    def close(self) -> None:
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ProbeHistory:
    """A training run's evaluation (:class:`sm_learner.run.Evaluation`): every member's loss,
    learning rate and, with a probe grid, Q_p and Q_h, appended to CSV histories.

    ``files``: {path: [(member index in the Trainer, the label its rows carry)]}: one history for
    every member (sm-replay) or one per group of members (a reproduce part's regimes)."""

    def __init__(self, files: dict, motor_grid=None, positions=None):
        self.files = {Path(p): [(int(i), int(label)) for i, label in members] for p, members in files.items()}
        self.motor_grid, self.positions = motor_grid, positions
        self.last: list[dict] | None = None     # the last evaluation's Q_p/Q_h per member (None: no grid)
        self._open: dict[Path, History] = {}

    def open(self, resumed_from: int | None) -> None:
        for path in self.files:
            if resumed_from is not None:
                truncate_history(path, resumed_from)     # the resumed step is logged again
            self._open[path] = History(path, append=resumed_from is not None)

    def __call__(self, trainer, step: int, losses) -> None:
        grid = self.motor_grid
        qs = trainer.evaluate(grid, self.positions) if grid is not None else [{}] * trainer.members
        lrs = trainer.lr()
        for path, members in self.files.items():
            for i, label in members:
                self._open[path].log(step, label, losses[i], qs[i].get("Q_p"), qs[i].get("Q_h"), lrs[i])
        self.last = qs if grid is not None else None

    def close(self) -> None:
        for h in self._open.values():
            h.close()
        self._open.clear()


def read_history(path) -> dict:
    """Columns as numpy arrays (float64; step/member as int64)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = {}
    for c in COLUMNS:
        vals = [r.get(c, "") for r in rows]
        arr = np.array([float(v) if v not in ("", None) else np.nan for v in vals], dtype=np.float64)
        out[c] = arr.astype(np.int64) if c in ("step", "member") else arr
    return out


def truncate_history(path, from_step: int) -> None:
    """Drop the rows of steps >= ``from_step`` (the steps a resumed run logs again)."""
    path = Path(path)
    if not path.exists() or path.stat().st_size == 0:
        return
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(rows[0]) != COLUMNS:
        raise ValueError(f"{path}: not a metrics history (header {rows[0] if rows else None})")
    keep = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) < from_step]
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(keep)
