"""Checkpoints: ``torch.save`` of a dict of CPU tensors and plain types
(RNG states and normalisers as JSON strings), read back with
``torch.load(weights_only=True)``; written to a temporary file in the same
folder, fsynced, then ``os.replace``d over the target, so an interrupted save
never damages the previous checkpoint."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import torch

from .errors import CheckpointError

REQUIRED = ("format", "config", "motor_dim", "sensation_dim", "members", "seeds", "model",
            "exp_avg", "exp_avg_sq", "member_steps", "stopped", "step_count", "rng_states", "normalizers")


def save_state(state: dict, path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def load_state(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, bad pickle, ...
        raise CheckpointError(f"checkpoint {path} is unreadable (truncated or corrupt): {exc}") from exc
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path} does not hold a dict")
    missing = [k for k in REQUIRED if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {path} lacks fields {missing}")
    if state["format"] != "sm_learner.checkpoint/1":
        raise CheckpointError(f"checkpoint {path} has unknown format {state['format']!r}")
    return state


def save_checkpoint(trainer, path, run: dict | None = None) -> None:
    """The Trainer's state; ``run``: the training run's own record (its identity, its seconds),
    kept as a JSON string so the file stays readable with ``weights_only=True``."""
    state = trainer.state_dict()
    if run is not None:
        state["run"] = json.dumps(run, sort_keys=True)
    save_state(state, path)


def load_checkpoint(path, device=None):
    return load_checkpoint_with_run(path, device)[0]


def load_checkpoint_with_run(path, device=None):
    """(Trainer, the run's record: {} when the checkpoint holds none)."""
    state = load_state(path)
    try:
        run = json.loads(state.get("run") or "{}")
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} has an unreadable run record: {exc}") from None
    return _trainer_from(state, path, device), run


def _trainer_from(state: dict, path, device):
    from .trainer import Trainer
    try:
        return Trainer.from_state_dict(state, device=device)
    except CheckpointError:
        raise
    except Exception as exc:
        raise CheckpointError(f"checkpoint {path} does not match the model: {exc}") from exc
