"""sm_sim: pure simulation core (no ROS) for the sensorimotor-prediction reproduction.

Public API: make_world, World, SimConfigError, Exploration, TransitionBatch, StepResult,
Transition, REGIMES, streams.
"""
from .errors import SimConfigError
from .exploration import REGIMES, Exploration, StepResult, Transition, TransitionBatch
from .seeding import Streams, streams
from .worlds import WORLDS, ArmWorld, DiscreteWorld, World, make_world

__all__ = ["SimConfigError", "make_world", "World", "DiscreteWorld", "ArmWorld", "WORLDS",
           "REGIMES", "Exploration", "TransitionBatch", "StepResult", "Transition", "streams", "Streams"]
