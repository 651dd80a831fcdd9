"""Field checks and conversions every codec shares (float32 arrays, stamps, message types):
each raises :class:`ContractError` naming the field and the value."""
from __future__ import annotations

import array
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time

from .errors import ContractError


def stamp_from_ns(ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _finite(field_name: str, values: np.ndarray) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        first = int(np.flatnonzero(bad.reshape(-1))[0])
        raise ContractError(field_name, values.reshape(-1)[first].item(),
                            f"{int(bad.sum())} non-finite value(s), first at flat index {first}")


def _as_f32(field_name: str, values: Any, ndim: int) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != ndim:
        raise ContractError(field_name, arr.shape, f"expected a {ndim}-D array")
    if arr.size == 0:
        raise ContractError(field_name, arr.shape, "empty")
    if not np.issubdtype(arr.dtype, np.number):
        raise ContractError(field_name, arr.dtype, "not numeric")
    arr32 = np.ascontiguousarray(arr, dtype=np.float32)
    _finite(field_name, arr32)
    return arr32


def _f32(x: float) -> float:
    return float(np.float32(x))


def _f32_array(values: np.ndarray) -> array.array:
    out = array.array("f")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float32).tobytes())
    return out


def _check_type(msg: Any, cls: type, field_name: str = "msg") -> None:
    if not isinstance(msg, cls):
        raise ContractError(field_name, type(msg).__name__, f"expected {cls.__module__.split('.')[0]}/{cls.__name__}")
