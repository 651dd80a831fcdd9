"""The agent's side of a real arm (pure, no ROS): robot config, pairing of its own streams into
transitions, and the stand-in arm's motion model used by ``sm-fake-arm``."""
from .config import (COMMAND_TYPES, IMAGE_ENCODINGS, SENSATION_TYPES, GroundTruthConfig, RobotConfig,
                     RobotConfigError, load_robot_config, robot_config_from_dict)
from .pairing import (HeldOut, MESSAGE_REJECTS, SAMPLE_FAILURES, PairedTransition, Pairer, Sample, clean_ranges,
                      image_sensation)

__all__ = ["COMMAND_TYPES", "IMAGE_ENCODINGS", "SENSATION_TYPES", "GroundTruthConfig", "RobotConfig",
           "RobotConfigError", "load_robot_config", "robot_config_from_dict", "MESSAGE_REJECTS", "SAMPLE_FAILURES",
           "HeldOut", "PairedTransition", "Pairer", "Sample", "clean_ranges", "image_sensation"]
