"""The experiments of ``sm-reproduce``: the paper's grid (``main``) and the controls and ablations a
reviewer asks for (``ablations``), each a :class:`Case` of one world under some regimes, with its
schedule. A case trains as one batched Trainer per regime (a *part*)."""
from __future__ import annotations

import hashlib
import importlib.util
import json
from dataclasses import dataclass, field, replace
from typing import Any

from sm_sim import make_world

# A part's files under <out>/<case>/ (one part per regime of a case).
RESULT = "result_{}.json"
CHECKPOINT = "checkpoint_{}.pt"
FINAL = "final_{}.npz"

# The paper's values (../shared/paper_results.md): (loss, Q_p, Q_h); None where it gives none.
PAPER = {
    ("discrete", "MTM"): ("≈ 0.7", "≈ 0.13", "> 0.12"),
    ("discrete", "MM"): ("~1e-8", "≈ 0.07", "≈ 0.1"),
    ("discrete", "MMT"): ("≈ 3e-6", "≈ 2e-3", "≈ 3e-3"),
    ("arm", "MTM"): ("≈ 1.0", "≈ 0.12", "≈ 0.12"),
    ("arm", "MM"): ("≈ 0.07", "≈ 0.09", "≈ 0.12"),
    ("arm", "MMT"): ("≈ 0.25", "≈ 0.014", "≈ 0.014"),
    ("arm_rgb_h25", "MMT"): ("≈ 2.1", "≈ 0.014", "≈ 0.014"),
    ("arm_rgb_h3", "MMT"): ("—", "qualitatively similar", "—"),
    ("discrete_MTM_selu", "MTM"): ("≈ 0.7", "≈ 0.13", "overshoot ≈ 0.2 early, then ≈ 0.12"),
    ("discrete_MTM_relu", "MTM"): ("—", "no qualitative difference", "no overshoot"),
}

KEY_FIELDS = ("name", "world", "regimes", "steps", "transitions", "trials", "dim_h", "activation",
              "lr_decay_steps", "eval_every", "init", "world_params")


@dataclass
class Case:
    """One batched run: a world (with ``world_params``) under some regimes, ``trials`` trials each."""

    name: str
    world: str
    regimes: tuple
    steps: int
    transitions: int
    trials: int = 10
    dim_h: int = 3
    activation: str = "selu"
    lr_decay_steps: int = 0          # 0: the whole run (short runs); the paper: 1e6 of its 2e6 steps
    eval_every: int = 500
    init: str | None = None          # None: the model's default for the activation (glorot / torch)
    world_params: dict[str, Any] = field(default_factory=dict)
    group: str = "main"              # main: the paper's grid; ablation: controls and ablations
    what: str = ""                   # one line for results.md

    @property
    def members(self) -> list[tuple[str, int]]:
        return [(r, k) for r in self.regimes for k in range(self.trials)]

    def parts(self) -> list["Case"]:
        """One single-regime case per regime (what trains as one batched Trainer)."""
        return [replace(self, regimes=(r,)) for r in self.regimes]

    @property
    def tag(self) -> str:
        return "_".join(self.regimes)

    def make_world(self, seed: int):
        return make_world(self.world, seed, **self.world_params)

    def config_key(self, seed: int) -> dict:
        """What determines the result: a finished case or a checkpoint is reused only when this
        matches (the world's parameters included, so a changed world default reruns the case)."""
        d = {k: getattr(self, k) for k in KEY_FIELDS}
        d["regimes"] = list(self.regimes)
        d["seed"] = seed
        params = json.dumps(self.make_world(seed).params(), sort_keys=True, default=str)
        d["world_params_sha256"] = hashlib.sha256(params.encode()).hexdigest()[:16]
        return d


def mujoco_available() -> bool:
    """Whether the mujoco_arm cases can run here (``pip install '.[mujoco]'``)."""
    return importlib.util.find_spec("mujoco") is not None


def _steps(mode: str, scale: float) -> tuple[dict[str, int], int, int, int, int]:
    """Steps per kind of case, transitions per dataset, evaluation period, trials, LR decay."""
    decay = 0
    if mode == "paper":
        st = dict(discrete=2_000_000, arm=2_000_000, rgb=2_000_000, long=4_000_000)
        n, ev, tr, decay = 3_000_000, 10_000, 10, 1_000_000
    elif mode == "quick":
        st = dict(discrete=200, arm=200, rgb=100, long=200)
        n, ev, tr = 3_000, 100, 2
    else:
        # Long enough for the paper's metric result (calibrated with 3 trials: MMT Q_p 0.0013 on
        # the discrete world, 0.0116 on the arm, 0.0114 with the RGB camera at dim_H 25 after
        # 24,000 steps; 12,000 missed all three; MM's loss 7e-7), the SELU/ReLU case long enough
        # for its Q_h curves (docs/reproduction.md).
        st = dict(discrete=24_000, arm=24_000, rgb=24_000, long=40_000)
        n, ev, tr = 100_000, 250, 10
    return {k: max(1, int(round(v * scale))) for k, v in st.items()}, n, ev, tr, decay


LONG_RUN_FACTOR = 8          # the ablations' long run: 8x the arm's default schedule
LONG_RUN_TRIALS = 5


def main_cases(mode: str, trials: int | None, scale: float) -> list[Case]:
    """The paper's grid (``sm-reproduce`` with no ``--cases``)."""
    st, n, ev, tr, decay = _steps(mode, scale)
    tr = trials or tr
    kw = dict(eval_every=ev, lr_decay_steps=decay)
    cases = [
        Case("discrete", "discrete", ("MTM", "MM", "MMT"), st["discrete"], n, tr, **kw),
        Case("arm", "arm", ("MTM", "MM", "MMT"), st["arm"], n, tr, **kw),
        Case("arm_rgb_h25", "arm_rgb", ("MMT",), st["rgb"], n, tr, dim_h=25, **kw),
        Case("arm_rgb_h3", "arm_rgb", ("MMT",), st["rgb"], n, tr, dim_h=3, **kw),
        Case("discrete_MTM_selu", "discrete", ("MTM",), st["long"], n, tr, activation="selu", **kw),
        Case("discrete_MTM_relu", "discrete", ("MTM",), st["long"], n, tr, activation="relu", **kw),
    ]
    if mujoco_available():  # beyond the paper: the 3-D arm with dynamics (the optional mujoco extra)
        cases += [Case("mujoco_arm", "mujoco_arm", ("MTM", "MM", "MMT"), st["arm"], n, tr, **kw),
                  Case("mujoco_arm_h8", "mujoco_arm", ("MTM", "MM", "MMT"), st["arm"], n, tr, dim_h=8, **kw)]
    return cases


def ablation_cases(mode: str, trials: int | None, scale: float) -> list[Case]:
    """Controls and ablations (``--cases ablations``); docs/reproduction.md says why each."""
    st, n, ev, tr, decay = _steps(mode, scale)
    tr = trials or tr
    kw = dict(eval_every=ev, lr_decay_steps=decay, group="ablation")
    long_trials = min(tr, LONG_RUN_TRIALS) if trials is None else tr
    arm3, arm2 = ("MTM", "MM", "MMT"), ("MTM", "MMT")   # MM never translates: its A = 12 runs serve every A
    cases = []
    for amp in (6.0, 9.0):
        cases.append(Case(f"arm_A{amp:g}", "arm", arm2, st["arm"], n, tr, world_params={"translation_amplitude": amp},
                          what=f"arm, translations up to ±{amp:g} (the paper's size: ±12)", **kw))
    cases.append(Case("arm_open", "arm", arm3, st["arm"], n, tr, world_params={"clear_reach": False},
                      what="arm, ±12, objects allowed within the arm's reach (clear_reach off)", **kw))
    for amp in (6.0, 9.0):
        cases.append(Case(f"arm_A{amp:g}_open", "arm", arm2, st["arm"], n, tr,
                          world_params={"translation_amplitude": amp, "clear_reach": False},
                          what=f"arm, ±{amp:g}, clear_reach off", **kw))
    long_steps = st["arm"] * (2 if mode == "quick" else LONG_RUN_FACTOR)
    cases.append(Case("arm_long", "arm", ("MTM", "MM"), long_steps, n, long_trials,
                      what=f"arm, ±12, {LONG_RUN_FACTOR}x the default schedule", **kw))
    cases.append(Case("arm_long_A6", "arm", ("MTM",), long_steps, n, long_trials,
                      world_params={"translation_amplitude": 6.0},
                      what=f"arm, ±6 (the earlier default), {LONG_RUN_FACTOR}x the default schedule", **kw))
    for coords in ("integer", "symmetric"):
        cases.append(Case(f"discrete_{coords}", "discrete", arm3, st["discrete"], n, tr,
                          world_params={"coordinates": coords},
                          what=f"discrete world, polynomials of {coords} coordinates (default: x/10)", **kw))
    cases.append(Case("discrete_MTM_relu_glorot", "discrete", ("MTM",), st["long"], n, tr, activation="relu",
                      init="glorot", what="ReLU with the SELU networks' initialisation (Glorot uniform, zero "
                                          "biases)", **kw))
    for pct in (1, 5):
        cases.append(Case(f"arm_noise{pct}", "arm", arm3, st["arm"], n, tr, world_params={"sensor_noise": pct / 100},
                          what=f"arm, Gaussian noise of {pct} % of the range on every ray", **kw))
        cases.append(Case(f"arm_rgb_h25_noise{pct}", "arm_rgb", ("MMT",), st["rgb"], n, tr, dim_h=25,
                          world_params={"sensor_noise": pct / 100},
                          what=f"RGB camera, dim_H 25, Gaussian noise of {pct} % on every colour", **kw))
    return cases


def longest_first(units: list[Case]) -> list[Case]:
    """The parts by their training work (steps x trials), largest first, ties in the given order:
    with a few workers, a long part started last would otherwise run alone at the end (the 8x long
    run took an hour beside parts of seven minutes)."""
    return sorted(units, key=lambda c: -c.steps * c.trials)


GROUPS = ("main", "ablations", "all")


def schedule(mode: str = "default", trials: int | None = None, scale: float = 1.0) -> dict[str, Case]:
    """Every case of a run, the paper's grid first. ``default``: the paper's metric result on 2
    idle CPU cores; ``paper``: the paper's 2e6 steps on 3e6 transitions (a GPU's work); ``quick``:
    the CI smoke size. ``scale`` multiplies every case's steps."""
    return {c.name: c for c in main_cases(mode, trials, scale) + ablation_cases(mode, trials, scale)}


def select(table: dict[str, Case], names: list[str] | None) -> list[Case]:
    """The cases ``--cases`` names: case names, or a group (``main``, the default; ``ablations``;
    ``all``). An unknown name is a ValueError listing the known ones."""
    names = names or ["main"]
    out: list[Case] = []
    for name in names:
        if name in GROUPS:
            want = {"main": ("main",), "ablations": ("ablation",), "all": ("main", "ablation")}[name]
            picked = [c for c in table.values() if c.group in want]
        elif name in table:
            picked = [table[name]]
        else:
            raise ValueError(f"cases={name}: unknown (known: {', '.join(GROUPS + tuple(table))})")
        out += [c for c in picked if c not in out]
    return out
