"""What the pairer takes in and gives out, as plain values: a sample (one command's or rest's
outcome), a paired transition, a sensation (a LaserScan's cleaned ranges, an image kept raw until
paired, resized on decoding), and the held-out probe states."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence, Union

import numpy as np

from .config import RAY_DEFAULTS


@dataclass
class Sample:
    """One command's outcome: the settled motor state and what was sensed there, or why not."""
    index: int
    target: np.ndarray
    motor: Optional[np.ndarray] = None
    sensation: Optional[np.ndarray] = None
    ground_truth: Optional[np.ndarray] = None
    settled_stamp_ns: Optional[int] = None
    sensation_stamp_ns: Optional[int] = None
    failure: Optional[str] = None
    detail: str = ""                 # what was seen, for a failed sample

    @property
    def ok(self) -> bool:
        return self.failure is None


@dataclass
class PairedTransition:
    m_t: np.ndarray
    s_t: np.ndarray
    m_t1: np.ndarray
    s_t1: np.ndarray
    p_t: Optional[np.ndarray] = None
    p_t1: Optional[np.ndarray] = None
    index: int = 0                   # transition k: commands 2k and 2k+1


class RawImage:
    """A sensor_msgs/Image kept as its bytes (uint8) until it is paired: a 640x480 RGB frame is
    0.9 MB here and 3.7 MB decoded, and most frames are never used."""

    __slots__ = ("height", "width", "encoding", "step", "data", "is_bigendian", "resize")

    def __init__(self, height: int, width: int, encoding: str, step: int, data, is_bigendian: int = 0,
                 resize: Optional[tuple[int, int]] = None) -> None:
        self.height, self.width, self.encoding, self.step = int(height), int(width), str(encoding), int(step)
        self.data = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
        self.is_bigendian = int(is_bigendian)
        self.resize = resize                 # (width, height), or None

    @property
    def nbytes(self) -> int:
        return int(self.data.nbytes)

    def decode(self) -> np.ndarray:
        """The float32 RGB sensation in [0, 1], resized (area average) when asked; ValueError naming
        the field when it cannot be."""
        v = image_sensation(self.height, self.width, self.encoding, self.step, self.data, self.is_bigendian)
        if self.resize is None or tuple(self.resize) == (self.width, self.height):
            return v
        return resize_image(v, self.height, self.width, self.resize)


SensationValue = Union[np.ndarray, RawImage, None]


@dataclass
class Stamped:
    stamp_ns: int
    values: SensationValue           # None: an invalid reading (its stamp still counts)
    nbytes: int = 0


def clean_ranges(ranges: Sequence[float], range_max: float, no_return: Optional[float] = None,
                 range_min: float = 0.0, policy: Optional[dict] = None) -> np.ndarray:
    """LaserScan ranges as a sensation. +inf (no return, REP 117) becomes ``no_return`` (default the
    scan's ``range_max``), -inf (too close) becomes 0. NaN, finite values below ``range_min`` and
    above ``range_max`` follow ``policy`` (``sensation.invalid_rays``): ``reject`` leaves NaN (the
    reading is invalid), ``zero``, ``no_return``, ``min`` (range_min) or ``keep``."""
    r = np.asarray(ranges, dtype=np.float32).copy()
    if r.size and np.float32(range_min) <= r.min() and r.max() <= np.float32(range_max):
        return r        # every ray finite and within [range_min, range_max] (NaN fails both tests): as it is
    return _ray_policy(r, range_max, no_return, range_min, policy)


def _ray_policy(r: np.ndarray, range_max: float, no_return: Optional[float], range_min: float,
                policy: Optional[dict]) -> np.ndarray:
    """clean_ranges' rules applied ray by ray, in place on ``r`` (float32)."""
    pol = {**RAY_DEFAULTS, **(policy or {})}
    far_value = np.float32(range_max if no_return is None else no_return)
    nan = np.isnan(r)
    below = np.isfinite(r) & (r < np.float32(range_min)) if range_min > 0 else np.zeros(r.shape, bool)
    above = np.isfinite(r) & (r > np.float32(range_max)) if range_max > 0 else np.zeros(r.shape, bool)
    r[np.isposinf(r)] = far_value
    r[np.isneginf(r)] = 0.0
    for mask, action in ((nan, pol["nan"]), (below, pol["below_min"]), (above, pol["above_max"])):
        if not mask.any() or action == "keep":
            continue
        r[mask] = {"reject": np.float32(np.nan), "zero": np.float32(0.0), "no_return": far_value,
                   "min": np.float32(range_min)}[action]
    return r


def image_sensation(height: int, width: int, encoding: str, step: int, data,
                    is_bigendian: int = 0) -> np.ndarray:
    """A sensor_msgs/Image as a flat float32 RGB sensation in [0, 1] (rgb8, bgr8, mono8, 32FC3).

    mono8 gives one value per pixel. Raises ValueError naming the field for anything else.
    """
    channels = {"rgb8": 3, "bgr8": 3, "mono8": 1, "32FC3": 3}
    if encoding not in channels:
        raise ValueError(f"encoding={encoding!r}: must be one of {', '.join(channels)}")
    if height <= 0 or width <= 0:
        raise ValueError(f"height x width={height}x{width}: must be positive")
    item = 4 if encoding == "32FC3" else 1
    row = width * channels[encoding] * item
    if step < row:
        raise ValueError(f"step={step}: a {encoding} row of width {width} needs {row} bytes")
    raw = data if isinstance(data, np.ndarray) else np.frombuffer(bytes(data), dtype=np.uint8)
    if raw.size != step * height:
        raise ValueError(f"data={raw.size} bytes: expected step*height = {step * height}")
    rows = raw.reshape(height, step)[:, :row]
    if encoding == "32FC3":
        v = np.ascontiguousarray(rows).view(">f4" if is_bigendian else "<f4").astype(np.float32).reshape(-1)
    else:
        v = rows.astype(np.float32).reshape(-1) / np.float32(255.0)
        if encoding == "bgr8":
            v = v.reshape(-1, 3)[:, ::-1].reshape(-1)
    return np.ascontiguousarray(v, dtype=np.float32)


def resize_image(values: np.ndarray, height: int, width: int, size: tuple[int, int]) -> np.ndarray:
    """A flat image (channels last) resized to ``size`` = (width, height): each output pixel is the
    mean of the input pixels whose centres fall in it (a box filter; nearest when enlarging)."""
    out_w, out_h = int(size[0]), int(size[1])
    img = values.reshape(height, width, -1)
    rows = np.minimum((np.arange(height) * out_h) // height, out_h - 1)
    cols = np.minimum((np.arange(width) * out_w) // width, out_w - 1)
    if out_h > height or out_w > width:    # enlarging: nearest
        ri = np.minimum((np.arange(out_h) * height) // out_h, height - 1)
        ci = np.minimum((np.arange(out_w) * width) // out_w, width - 1)
        return np.ascontiguousarray(img[ri][:, ci], dtype=np.float32).reshape(-1)
    acc = np.zeros((out_h, width, img.shape[2]), np.float64)
    np.add.at(acc, rows, img)
    acc2 = np.zeros((out_h, out_w, img.shape[2]), np.float64)
    np.add.at(acc2, (slice(None), cols), acc)
    counts = np.bincount(rows, minlength=out_h)[:, None, None] * np.bincount(cols, minlength=out_w)[None, :, None]
    return (acc2 / counts).astype(np.float32).reshape(-1)


class HeldOut:
    """Visited states held out of training, with their true positions: the evaluator's probe set."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.motor: list[np.ndarray] = []
        self.position: list[np.ndarray] = []

    @property
    def full(self) -> bool:
        return len(self.motor) >= self.size

    def take(self, t) -> bool:
        """Keep transition ``t``'s two states; True when it is held out (not trained on)."""
        if self.full:
            return False
        self.motor += [t.m_t, t.m_t1]
        self.position += [t.p_t, t.p_t1]
        return True
