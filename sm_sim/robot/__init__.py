"""The agent's side of a real arm (pure, no ROS): robot config, pairing of its own streams into
transitions, and the stand-in arm's motion model used by ``sm-fake-arm``."""
from .config import (COMMAND_TYPES, IMAGE_ENCODINGS, RAY_POLICIES, SENSATION_TYPES, STAMP_SOURCES, GroundTruthConfig,
                     RobotConfig, RobotConfigError, load_robot_config, move_duration, peak_velocity,
                     robot_config_from_dict)
from .clock_watch import LatencyWatch
from .failures import FIXES, MESSAGE_REJECTS, SAMPLE_FAILURES
from .pairing import Pairer
from .readings import HeldOut, PairedTransition, RawImage, Sample, clean_ranges, image_sensation

__all__ = ["COMMAND_TYPES", "IMAGE_ENCODINGS", "RAY_POLICIES", "SENSATION_TYPES", "STAMP_SOURCES", "GroundTruthConfig",
           "RobotConfig", "RobotConfigError", "load_robot_config", "move_duration", "peak_velocity",
           "robot_config_from_dict", "FIXES", "MESSAGE_REJECTS", "SAMPLE_FAILURES", "HeldOut", "LatencyWatch",
           "PairedTransition", "Pairer", "RawImage", "Sample", "clean_ranges", "image_sensation"]
