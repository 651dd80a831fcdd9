"""Pure learning core (no ROS): siamese sensorimotor predictive network,
batched multi-trial training, normalisation, Q_p/Q_h metrics, checkpoints.

The names below load on first use (PEP 562): importing a shell of this package (``sm-launch``
imports ``sm_learner.experiment.launch``) no longer imports torch, so the launcher is up and
holding its signal handlers within a fraction of a second instead of after torch's import.
"""
from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "ReplayBuffer": "data", "TransitionData": "data", "select_device": "device",
    "CheckpointError": "errors", "LearnerDataError": "errors", "NotReadyError": "errors",
    "TrainingDivergedError": "errors", "dissimilarities": "metrics", "q_h": "metrics", "q_p": "metrics",
    "SensorimotorNet": "model", "Normalizer": "normalization", "TrainConfig": "trainer", "Trainer": "trainer",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'sm_learner' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
