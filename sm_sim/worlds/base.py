"""Common interface of all worlds."""
from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import SimConfigError


class World:
    """Common interface of the worlds (discrete grid, arm in a room, arm with RGB camera).

    Attributes: ``name``, ``joint_names``, ``motor_low``/``motor_high`` ((n_m,) float64),
    ``sensation_kind`` ("abstract", "distance" or "rgb"), ``sensation_size``, ``seed``.
    Motor arrays are (n, n_m) float64, translations (n, 2) float64; ``sense`` returns
    float32 sensations (NaN rows where invalid) and a boolean validity mask.
    """

    name: str
    joint_names: list[str]
    motor_low: np.ndarray
    motor_high: np.ndarray
    sensation_kind: str
    sensation_size: int
    seed: int

    @property
    def n_motors(self) -> int:
        return len(self.joint_names)

    # -- validation ---------------------------------------------------------------------
    def validate_motor(self, motor: Any) -> np.ndarray:
        """Return ``motor`` as an (n, n_m) float64 array (a single (n_m,) command gives n=1).

        Raises SimConfigError naming 'motor' for a wrong shape, a non-finite value or a
        value outside [motor_low, motor_high].
        """
        try:
            m = np.asarray(motor, dtype=np.float64)
        except (TypeError, ValueError):
            raise SimConfigError("motor", motor, f"must be numeric with {self.n_motors} components") from None
        if m.ndim == 1:
            m = m[None, :]
        if m.ndim != 2 or m.shape[1] != self.n_motors:
            raise SimConfigError("motor", motor, f"must have {self.n_motors} components per command "
                                 f"({', '.join(self.joint_names)}), got shape {np.shape(motor)}")
        if not np.all(np.isfinite(m)):
            raise SimConfigError("motor", motor, "must be finite")
        if np.any(m < self.motor_low) or np.any(m > self.motor_high):
            raise SimConfigError("motor", motor, f"must lie within [{self.motor_low.tolist()}, "
                                 f"{self.motor_high.tolist()}]")
        return m

    def validate_translation(self, translation: Any, n: int) -> np.ndarray:
        """Return ``translation`` as (n, 2) float64; a single (2,) translation is broadcast."""
        try:
            t = np.asarray(translation, dtype=np.float64)
        except (TypeError, ValueError):
            raise SimConfigError("translation", translation, "must be numeric (n, 2)") from None
        if t.shape == (2,):
            t = np.broadcast_to(t, (n, 2))
        if t.shape != (n, 2):
            raise SimConfigError("translation", translation, f"must have shape ({n}, 2) or (2,), got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise SimConfigError("translation", translation, "must be finite")
        return t

    # -- interface (implemented by subclasses) --------------------------------------------
    def sample_motor(self, rng: np.random.Generator, n: int) -> np.ndarray:
        raise NotImplementedError

    def sample_translation(self, rng: np.random.Generator, n: int) -> np.ndarray:
        raise NotImplementedError

    def sensor_position(self, motor: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def sense(self, motor: np.ndarray, translation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def probe_grid(self) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def params(self) -> dict:
        return {}

    def describe(self) -> dict:
        """Plain JSON-able description: common fields plus the world's parameters."""
        return {
            "world": self.name,
            "seed": int(self.seed),
            "joint_names": list(self.joint_names),
            "motor_low": [float(x) for x in self.motor_low],
            "motor_high": [float(x) for x in self.motor_high],
            "sensation_kind": self.sensation_kind,
            "sensation_size": int(self.sensation_size),
            **self.params(),
        }

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r} seed={self.seed}>"
