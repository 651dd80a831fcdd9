"""The discrete world: a 10 x 10 torus grid of 4 random order-3 polynomial channels."""
from __future__ import annotations

import numpy as np

from ..errors import SimConfigError, check_positive_int
from ..seeding import streams
from .base import World


class DiscreteWorld(World):
    """Grid world of the paper (section "Agent-Environment setups").

    * The environment is a ``grid_size`` x ``grid_size`` (default 10) torus. Each cell carries
      ``n_channels`` (default 4) sensory values; channel c is a random polynomial of total
      degree ``degree`` (default 3) of the cell coordinates (x/grid_size, y/grid_size) with
      standard-normal coefficients, then standardised to zero mean and unit variance over
      the grid (so channels are O(1)). The whole table is precomputed: sensing is a lookup.
    * The agent explores a ``window`` x ``window`` (default 5) section: positions
      p = (x, y) in {0..window-1}^2. Motor m = [m1, m2, m3] with p = [sqrt(m1), sqrt(m2)],
      so the lattice values are m1, m2 in {0, 1, 4, 9, 16}; m3 in {0, .., window-1} is
      superfluous (has no effect on p nor on the sensation).
    * Uniform motor sampling = uniform over the lattice values (each of the 3 components
      independently). A command inside [motor_low, motor_high] but off the lattice maps to
      p = round(sqrt(m)); a command outside the range or non-finite raises SimConfigError.
    * Translation: integer offsets uniform in {0..grid_size-1}^2 (the whole torus, i.e. an
      amplitude equal to the world size). The sensor at p sees cell (p + t) mod grid_size.
      Non-integer translations are rounded to the nearest integer.
    * Every motor state is valid (no discards).
    """

    name = "discrete"
    sensation_kind = "abstract"

    COORDINATES = ("fraction", "integer", "symmetric")

    def __init__(self, seed: int, grid_size: int = 10, window: int = 5, n_channels: int = 4, degree: int = 3,
                 coordinates: str = "fraction"):
        self.grid_size = check_positive_int("grid_size", grid_size)
        self.window = check_positive_int("window", window)
        self.n_channels = check_positive_int("n_channels", n_channels)
        if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 0:
            raise SimConfigError("degree", degree, "must be a non-negative integer")
        self.degree = int(degree)
        if coordinates not in self.COORDINATES:
            raise SimConfigError("coordinates", coordinates, f"must be one of {', '.join(self.COORDINATES)}")
        self.coordinates = coordinates
        if self.window > self.grid_size:
            raise SimConfigError("window", window, f"must not exceed grid_size={self.grid_size}")
        rng = streams(seed).world
        self.seed = int(seed)
        self.joint_names = ["m1", "m2", "m3"]
        w = self.window
        self.motor_low = np.zeros(3)
        self.motor_high = np.array([(w - 1) ** 2, (w - 1) ** 2, w - 1], dtype=np.float64)
        self.sensation_size = self.n_channels

        g = self.grid_size
        cells = np.arange(g, dtype=np.float64)
        axis = {"fraction": cells / g, "integer": cells,
                "symmetric": 2.0 * cells / max(g - 1, 1) - 1.0}[coordinates]
        xs, ys = np.meshgrid(axis, axis, indexing="ij")
        exps = [(i, j) for i in range(self.degree + 1) for j in range(self.degree + 1 - i)]
        self.coefficients = rng.standard_normal((self.n_channels, len(exps)))
        self.monomials = exps
        mono = np.stack([xs ** i * ys ** j for i, j in exps], axis=-1)   # (g, g, n_mono)
        table = mono @ self.coefficients.T                              # (g, g, n_channels)
        table = table - table.mean(axis=(0, 1))
        std = table.std(axis=(0, 1))
        table = table / np.where(std > 0, std, 1.0)
        self.table = table.astype(np.float32)                           # (g, g, n_channels)
        self._lattice = np.arange(w, dtype=np.float64)

    def params(self) -> dict:
        out = {"grid_size": self.grid_size, "window": self.window, "n_channels": self.n_channels,
               "degree": self.degree}
        if self.coordinates != "fraction":  # the default keeps the parameters (and result keys) it had
            out["coordinates"] = self.coordinates
        return out

    def motor_values(self) -> list[list[float]]:
        """The lattice values of each motor component: [[0, 1, 4, 9, 16], [same], [0, .., 4]]."""
        k = self._lattice
        return [(k ** 2).tolist(), (k ** 2).tolist(), k.tolist()]

    def sample_motor(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, 3) motor states uniform over the lattice (one float draw per component)."""
        k = np.floor(rng.random((n, 3)) * self.window)
        k = np.minimum(k, self.window - 1)
        return np.stack([k[:, 0] ** 2, k[:, 1] ** 2, k[:, 2]], axis=1)

    def sample_translation(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, 2) integer offsets uniform over the torus, as float64."""
        t = np.floor(rng.random((n, 2)) * self.grid_size)
        return np.minimum(t, self.grid_size - 1)

    def sensor_position(self, motor: np.ndarray) -> np.ndarray:
        m = self.validate_motor(motor)
        return np.rint(np.sqrt(m[:, :2]))

    def sense(self, motor: np.ndarray, translation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = self.validate_motor(motor)
        t = self.validate_translation(translation, m.shape[0])
        p = np.rint(np.sqrt(m[:, :2])).astype(np.int64)
        cell = (p + np.rint(t).astype(np.int64)) % self.grid_size
        s = self.table[cell[:, 0], cell[:, 1]]
        return s, np.ones(m.shape[0], dtype=bool)

    def probe_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """All window^3 (125) lattice motor states, m1 slowest, and their positions p."""
        k = self._lattice
        k1, k2, k3 = np.meshgrid(k, k, k, indexing="ij")
        m = np.stack([k1.ravel() ** 2, k2.ravel() ** 2, k3.ravel()], axis=1)
        return m, self.sensor_position(m)
