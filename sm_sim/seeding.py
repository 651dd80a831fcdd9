"""One seed decides everything: SeedSequence(seed) spawned into independent named streams."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .errors import check_seed


class Streams(NamedTuple):
    world: np.random.Generator        # world parameters (polynomials, objects, colours)
    motor: np.random.Generator        # motor draws of the exploration
    translation: np.random.Generator  # environment translations of the exploration


def streams(seed: int) -> Streams:
    """Three independent generators from ``np.random.SeedSequence(seed).spawn(3)``.

    Always the same order (world, motor, translation), so a seed names the same streams
    wherever it is used (the world and the exploration take their own stream each).
    """
    seed = check_seed(seed)
    ss = np.random.SeedSequence(seed).spawn(3)
    return Streams(*(np.random.Generator(np.random.PCG64(s)) for s in ss))


def noise_stream(seed: int) -> np.random.Generator:
    """A fourth generator, the sensor's noise: ``SeedSequence(seed).spawn(4)[3]`` (the first
    three children are :func:`streams`' own, so adding it changed none of them)."""
    seed = check_seed(seed)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed).spawn(4)[3]))
