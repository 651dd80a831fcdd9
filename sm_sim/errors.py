"""The one exception type of the simulation core."""
from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np


def _short(value: Any, limit: int = 80) -> str:
    if isinstance(value, np.ndarray):
        text = np.array2string(value, threshold=8, precision=4)
    else:
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class SimConfigError(ValueError):
    """A bad simulation parameter or command; names the parameter and its value.

    Message format: ``"<name>=<value>: <reason>"``, e.g. ``"n_rays=0: must be a positive integer"``.
    """

    def __init__(self, name: str, value: Any, reason: str) -> None:
        self.name = name
        self.value = value
        self.reason = reason
        super().__init__(f"{name}={_short(value)}: {reason}")


def check_positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) <= 0:
        raise SimConfigError(name, value, "must be a positive integer")
    return int(value)


def check_positive_float(name: str, value: Any) -> float:
    try:
        ok = not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value) and value > 0
    except TypeError:
        ok = False
    if not ok:
        raise SimConfigError(name, value, "must be a positive finite number")
    return float(value)


def check_seed(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < 0:
        raise SimConfigError("seed", value, "must be a non-negative integer")
    return int(value)
