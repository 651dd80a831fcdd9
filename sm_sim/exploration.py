"""Exploration regimes: pair motor commands into transitions and move the environment.

Fixed semantics (see docs/sim.md):

* Transitions are NON-overlapping pairs of consecutive motor commands: commands 2k and 2k+1
  form transition k (m_t, m_t1); each command is drawn uniformly over the motor space
  (independent quadruplets, as in the paper).
* A pair where either half is invalid (sensor outside the room / inside an object) is
  discarded and counted; it is never replaced by guessing. ``collect`` keeps drawing pairs
  until it has exactly ``n_valid`` valid ones.
* MTM: a fresh translation is drawn before each command (each half of every pair).
  MM: the translation never changes (zero, the initial position).
  MMT: a fresh translation is drawn before the first pair and then every ``block_size``
  ATTEMPTED pairs (before pairs 0, B, 2B, ...), so 0..B valid transitions share one
  translation.
* Seeding: ``streams(seed)`` -> independent motor and translation generators (the world has its
  own stream). ``collect`` draws motors with ``world.sample_motor(motor_rng, 2*k)`` row-major
  (command 2k then 2k+1), and translations with ``world.sample_translation(translation_rng, j)``
  in command order, rewinding the generators so that they end exactly after the last pair it
  used. Therefore ``step`` fed the commands ``world.sample_motor(streams(seed).motor, ...)`` gives
  identical transitions, translations and counters, and alternating ``collect`` calls continue
  the same sequence.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .errors import SimConfigError, check_positive_int
from .seeding import streams
from .worlds.base import World

REGIMES = ("MTM", "MM", "MMT")


@dataclass
class TransitionBatch:
    """Valid transitions (float32). translation_* are ground truth, for recording only."""
    m_t: np.ndarray
    s_t: np.ndarray
    m_t1: np.ndarray
    s_t1: np.ndarray
    translation_t: np.ndarray
    translation_t1: np.ndarray
    attempted: int
    discarded: int

    def __len__(self) -> int:
        return int(self.m_t.shape[0])


@dataclass
class Transition:
    m_t: np.ndarray
    s_t: np.ndarray
    m_t1: np.ndarray
    s_t1: np.ndarray
    translation_t: np.ndarray
    translation_t1: np.ndarray


@dataclass
class StepResult:
    """Outcome of one motor command fed to ``Exploration.step``.

    sensation: (n_s,) float32, or None if the command is invalid.
    translation: (2,) float64 translation the command was sensed under.
    index: command index (0-based); half: 0 (m_t) or 1 (m_t1).
    transition: the completed valid transition when this command is a valid second half of a
    pair whose first half was valid too, else None. discarded: True when this command completed
    a pair that was discarded.
    """
    sensation: Optional[np.ndarray]
    valid: bool
    translation: np.ndarray
    index: int
    half: int
    transition: Optional[Transition] = None
    discarded: bool = False


class Exploration:
    """Pairs motor states into transitions and moves the environment as the regime says."""

    def __init__(self, world: World, regime: str, seed: int, block_size: int = 100):
        if regime not in REGIMES:
            raise SimConfigError("regime", regime, f"must be one of {', '.join(REGIMES)}")
        if not isinstance(world, World):
            raise SimConfigError("world", world, "must be a World (use make_world)")
        self.world = world
        self.regime = regime
        self.block_size = check_positive_int("block_size", block_size)
        st = streams(seed)
        self.seed = int(seed)
        self.motor_rng = st.motor
        self.translation_rng = st.translation
        self.translation = np.zeros(2)
        self.attempted = 0          # pairs completed (valid or not)
        self.discarded = 0          # pairs discarded
        self.commands = 0           # motor commands consumed (by step or collect)
        self._pending = None        # first half of the current pair in the step path

    @property
    def valid(self) -> int:
        return self.attempted - self.discarded

    @property
    def counters(self) -> dict:
        return {"attempted": self.attempted, "discarded": self.discarded, "valid": self.valid}

    # -- one-sample path ----------------------------------------------------------------
    def _translation_before(self, command_index: int) -> None:
        if self.regime == "MTM":
            self.translation = self.world.sample_translation(self.translation_rng, 1)[0]
        elif self.regime == "MMT" and command_index % 2 == 0 and (command_index // 2) % self.block_size == 0:
            self.translation = self.world.sample_translation(self.translation_rng, 1)[0]

    def step(self, motor: np.ndarray) -> StepResult:
        """Feed one motor command (n_m,); returns its sensation and, on a pair's second half,
        the completed transition or the discard. Raises SimConfigError for a bad command."""
        m = self.world.validate_motor(motor)
        if m.shape[0] != 1:
            raise SimConfigError("motor", motor, "step() takes exactly one command")
        return self.step_many(m)[0]

    def step_many(self, motors: np.ndarray) -> list[StepResult]:
        """Feed K consecutive motor commands (K, n_m) at once: exactly ``[step(m) for m in motors]``
        (same translations, sensations, pairs and counters), with one vectorised ``sense`` call.
        The whole batch is validated first, so a bad command changes nothing."""
        m = self.world.validate_motor(motors)
        n = m.shape[0]
        ts = np.empty((n, 2))
        for i in range(n):
            self._translation_before(self.commands + i)
            ts[i] = self.translation
        sensed, valid = self.world.sense(m, ts)
        results = []
        for i in range(n):
            idx = self.commands
            self.commands += 1
            ok = bool(valid[i])
            sens = sensed[i].copy() if ok else None
            t = ts[i].copy()
            half = idx % 2
            res = StepResult(sensation=sens, valid=ok, translation=t, index=idx, half=half)
            results.append(res)
            if half == 0:
                self._pending = (m[i].copy(), sens, t)
                continue
            m0, s0, t0 = self._pending
            self._pending = None
            self.attempted += 1
            if s0 is None or not ok:
                self.discarded += 1
                res.discarded = True
            else:
                res.transition = Transition(m0.astype(np.float32), s0, m[i].astype(np.float32), sens,
                                            t0.astype(np.float32), t.astype(np.float32))
        return results

    # -- batch path -------------------------------------------------------------------------
    def _translations_for(self, k0: int, c: int, rng: np.random.Generator):
        """Per-command translations (2c, 2) for pairs k0..k0+c-1 and a function giving the
        number of translation draws consumed by the first u pairs."""
        w = self.world
        if self.regime == "MM":
            return np.zeros((2 * c, 2)), (lambda u: 0)
        if self.regime == "MTM":
            return w.sample_translation(rng, 2 * c), (lambda u: 2 * u)
        B = self.block_size
        k = k0 + np.arange(c)
        first = (k0 - 1) // B
        n_new = (k0 + c - 1) // B - first
        table = np.vstack([self.translation[None], w.sample_translation(rng, n_new)])
        tp = table[k // B - first]
        return np.repeat(tp, 2, axis=0), (lambda u: (k0 + u - 1) // B - first)

    def collect(self, n_valid: int, progress: bool = False) -> TransitionBatch:
        """Draw pairs until exactly ``n_valid`` valid transitions are collected (vectorised)."""
        if isinstance(n_valid, bool) or not isinstance(n_valid, (int, np.integer)) or n_valid < 0:
            raise SimConfigError("n_valid", n_valid, "must be a non-negative integer")
        if self._pending is not None:
            raise SimConfigError("collect", "mid-pair", "step() left a pair half-done; feed its second half first")
        w = self.world
        parts = []
        have = 0
        attempted0, discarded0 = self.attempted, self.discarded
        rate = 1.0
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=n_valid, unit="tr", desc=f"{w.name}/{self.regime}")
        while have < n_valid:
            need = n_valid - have
            c = int(min(max(need / max(rate, 0.05) * 1.05 + 16, 64), 65536))
            mstate = self.motor_rng.bit_generator.state
            tstate = self.translation_rng.bit_generator.state
            k0 = self.attempted
            motors = w.sample_motor(self.motor_rng, 2 * c)
            trans, used_draws = self._translations_for(k0, c, self.translation_rng)
            s, v = w.sense(motors, trans)
            ok = v[0::2] & v[1::2]
            n_ok = int(ok.sum())
            rate = 0.7 * rate + 0.3 * max(n_ok / c, 0.01) if parts or have else max(n_ok / c, 0.01)
            if n_ok > need:
                u = int(np.flatnonzero(ok)[need - 1]) + 1      # pairs used
                # rewind the generators so they end right after pair u-1
                self.motor_rng.bit_generator.state = mstate
                w.sample_motor(self.motor_rng, 2 * u)
                self.translation_rng.bit_generator.state = tstate
                nd = used_draws(u)
                if nd:
                    w.sample_translation(self.translation_rng, nd)
            else:
                u = c
            ok = ok[:u]
            sel = np.flatnonzero(ok)
            parts.append((motors[2 * sel], s[2 * sel], motors[2 * sel + 1], s[2 * sel + 1],
                          trans[2 * sel], trans[2 * sel + 1]))
            if self.regime != "MM":
                self.translation = trans[2 * u - 1].copy()
            self.attempted += u
            self.discarded += u - len(sel)
            self.commands += 2 * u
            have += len(sel)
            if bar is not None:
                bar.update(len(sel))
            if have == 0 and self.attempted - attempted0 >= 200_000:
                raise SimConfigError("n_valid", n_valid, f"no valid transition in {self.attempted - attempted0} "
                                     f"attempted pairs: the world {w.name!r} leaves the sensor no free space")
        if bar is not None:
            bar.close()
        n_s = w.sensation_size
        n_m = w.n_motors
        if parts:
            cols = [np.concatenate([p[i] for p in parts]) for i in range(6)]
        else:
            cols = [np.zeros((0, n_m)), np.zeros((0, n_s)), np.zeros((0, n_m)), np.zeros((0, n_s)),
                    np.zeros((0, 2)), np.zeros((0, 2))]
        cols = [np.ascontiguousarray(c, dtype=np.float32) for c in cols]
        return TransitionBatch(*cols, attempted=self.attempted - attempted0,
                               discarded=self.discarded - discarded0)
