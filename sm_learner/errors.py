"""Exceptions raised by the learning core."""


class LearnerDataError(ValueError):
    """Training data is unusable (non-finite values, wrong shapes, empty)."""


class TrainingDivergedError(RuntimeError):
    """The loss became NaN/inf during training."""

    def __init__(self, message: str, step: int, members=None):
        super().__init__(message)
        self.step = step
        self.members = members


class CheckpointError(RuntimeError):
    """A checkpoint file is missing, truncated, corrupt or incompatible."""


class NotReadyError(RuntimeError):
    """An operation needs state that has not been set yet (e.g. normalisation)."""
