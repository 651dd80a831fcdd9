"""World implementations and the ``make_world`` factory."""
from __future__ import annotations

from ..errors import SimConfigError, check_seed
from .arm import ArmWorld
from .base import World
from .discrete import DiscreteWorld
from .mujoco_arm import MujocoArmWorld      # imports mujoco only when a world is built

WORLDS = ("discrete", "arm", "arm_rgb", "mujoco_arm")


def make_world(name: str, seed: int, **params) -> World:
    """Build a world by name ("discrete", "arm", "arm_rgb", "mujoco_arm"); ``params`` are its parameters.

    Unknown names or parameters and bad values raise SimConfigError naming them.
    """
    seed = check_seed(seed)
    if name == "discrete":
        cls, extra = DiscreteWorld, {}
    elif name == "arm":
        cls, extra = ArmWorld, {"sensor": "distance"}
    elif name == "arm_rgb":
        cls, extra = ArmWorld, {"sensor": "rgb"}
    elif name == "mujoco_arm":
        cls, extra = MujocoArmWorld, {}
    else:
        raise SimConfigError("world", name, f"must be one of {', '.join(WORLDS)}")
    import inspect
    allowed = set(inspect.signature(cls.__init__).parameters) - {"self", "seed", "sensor"}
    for key in params:
        if key not in allowed:
            raise SimConfigError(key, params[key], f"unknown parameter of world {name!r} "
                                 f"(known: {', '.join(sorted(allowed))})")
    return cls(seed, **extra, **params)


__all__ = ["World", "DiscreteWorld", "ArmWorld", "MujocoArmWorld", "make_world", "WORLDS", "SimConfigError"]
