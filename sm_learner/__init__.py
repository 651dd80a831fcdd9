"""Pure learning core (no ROS): siamese sensorimotor predictive network,
batched multi-trial training, normalisation, Q_p/Q_h metrics, checkpoints."""
from .data import ReplayBuffer, TransitionData
from .device import select_device
from .errors import CheckpointError, LearnerDataError, NotReadyError, TrainingDivergedError
from .metrics import dissimilarities, q_h, q_p
from .model import SensorimotorNet
from .normalization import Normalizer
from .trainer import TrainConfig, Trainer

__all__ = [
    "CheckpointError", "LearnerDataError", "NotReadyError", "Normalizer", "ReplayBuffer",
    "SensorimotorNet", "TrainConfig", "Trainer", "TrainingDivergedError", "TransitionData",
    "dissimilarities", "q_h", "q_p", "select_device",
]
