"""Training of K independent sensorimotor networks in one batched computation.

One code path serves the online learner (growing ReplayBuffer), offline bag
replay (TransitionData) and multi-trial sweeps (members=K, one dataset each).
Per member: own init seed, own sampling generator, own Adam moments and step
count (so its own LR schedule position), own normalisers, own early-stop flag.
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from typing import Callable, Sequence

import numpy as np
import torch

from .data import FIELDS, ReplayBuffer, TransitionData
from .device import apply_thread_policy, select_device
from .errors import LearnerDataError, NotReadyError, TrainingDivergedError
from .fused import FusedStep
from .metrics import DistanceCache, dissimilarities_many
from .model import SensorimotorNet
from .normalization import Normalizer


@dataclass
class TrainConfig:
    """Paper defaults (Appendix A)."""

    batch_size: int = 100
    lr_start: float = 1e-3
    lr_end: float = 1e-5
    lr_decay_steps: int = 1_000_000
    max_steps: int = 2_000_000
    stop_loss: float = 1e-8
    dim_h: int = 3
    activation: str = "selu"
    init: str | None = None       # None: "glorot" for selu, "torch" for relu (see model.py)
    seed: int = 0
    eval_every: int = 1000
    status_every: int = 1000      # one-line status period when tqdm is off
    adam_betas: tuple = (0.9, 0.999)
    adam_eps: float = 1e-8

    def lr_at(self, step):
        """Learning rate for the update that follows `step` completed updates."""
        frac = np.minimum(np.asarray(step, dtype=np.float64) / max(self.lr_decay_steps, 1), 1.0)
        return self.lr_start + (self.lr_end - self.lr_start) * frac

    def to_dict(self) -> dict:
        d = asdict(self)
        d["adam_betas"] = list(self.adam_betas)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        d = dict(d)
        if "adam_betas" in d:
            d["adam_betas"] = tuple(d["adam_betas"])
        return cls(**d)


def _sampler_rng(seed: int) -> np.random.Generator:
    # distinct stream from the torch init generator seeded with the same number
    return np.random.Generator(np.random.PCG64([int(seed) & 0xFFFFFFFF, 0x5EED]))


STEP_IMPLS = ("auto", "fused", "aten", "autograd")


def _log(msg: str) -> None:
    print(f"[sm_learner] {msg}", file=sys.stderr, flush=True)


_logged: set = set()


class Trainer:
    """K independent networks trained in one batched computation (see the module docstring).

    ``step_impl`` picks how a step's gradients are computed (all give the same loss curve
    within float noise): ``"fused"`` the hand-written backward with compiled C kernels
    (CPU float32; the default on CPU when a C compiler is there), ``"aten"`` the same
    hand-written backward with ATen ops (bit-identical to autograd; the CPU fallback),
    ``"autograd"`` torch.autograd on the model (the reference; the default on CUDA).
    ``"auto"`` (default) picks as said; the env var ``SM_LEARNER_STEP`` overrides it.
    ``threads``: torch CPU threads; None applies the one-thread-per-process default unless
    the process already chose (see :func:`sm_learner.device.apply_thread_policy`).
    """

    def __init__(self, config: TrainConfig, motor_dim: int, sensation_dim: int, members: int = 1,
                 seeds: Sequence[int] | None = None, device=None, step_impl: str = "auto",
                 threads: int | None = None):
        self.config = config
        self.motor_dim, self.sensation_dim = int(motor_dim), int(sensation_dim)
        self.members = int(members)
        if seeds is None:
            seeds = [config.seed + k for k in range(self.members)]
        self.seeds = [int(s) for s in seeds]
        if len(self.seeds) != self.members:
            raise ValueError(f"got {len(self.seeds)} seeds for {self.members} members")
        self.device = select_device(device)
        self.model = SensorimotorNet(motor_dim, sensation_dim, config.dim_h, config.activation,
                                     self.members, self.seeds, init=config.init).to(self.device)
        self.params = list(self.model.parameters())
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        self.member_steps = np.zeros(self.members, dtype=np.int64)   # updates applied per member
        self.stopped = np.zeros(self.members, dtype=bool)
        self.last_loss = np.full(self.members, np.nan)
        self.step_count = 0                                            # step() calls
        self.rngs = [_sampler_rng(s) for s in self.seeds]
        self.motor_norm: list[Normalizer] | None = None
        self.sens_norm: list[Normalizer] | None = None
        self._norm_t = None
        # fused Adam for the all-members-active case (see _adam); False -> always the masked path
        self.use_fused = hasattr(torch, "_fused_adam_") and self.device.type in ("cpu", "cuda")
        if self.device.type == "cpu":
            apply_thread_policy(threads)
        self.step_impl = self._pick_step_impl(step_impl)
        self._fused = FusedStep(self.model, use_kernels=self.step_impl == "fused") \
            if self.step_impl in ("fused", "aten") else None
        if self.step_impl == "fused" and self._fused.lib is None:  # kernels could not be built
            self.step_impl = "aten"
        self._distances = DistanceCache()
        key = (self.step_impl, self.device.type)
        if key not in _logged:
            _logged.add(key)
            from . import cpu_kernels
            why = f" ({cpu_kernels.reason()})" if self.step_impl == "aten" and cpu_kernels.reason() else ""
            _log(f"trainer step: {self.step_path}{why}, device {self.device}, "
                 f"torch threads {torch.get_num_threads()}")

    def _pick_step_impl(self, step_impl: str) -> str:
        step_impl = os.environ.get("SM_LEARNER_STEP", "") or step_impl
        if step_impl not in STEP_IMPLS:
            raise ValueError(f"step_impl must be one of {STEP_IMPLS}, got {step_impl!r}")
        if step_impl == "auto":
            return "fused" if self.device.type == "cpu" else "autograd"
        if step_impl == "fused" and self.device.type != "cpu":
            return "aten"
        return step_impl

    @property
    def step_path(self) -> str:
        """Which step implementation runs, in words (for logs and benchmark records)."""
        return {"fused": "hand-written backward + fused C kernels",
                "aten": "hand-written backward, ATen ops",
                "autograd": "torch.autograd"}[self.step_impl]

    # ------------------------------------------------------------------ normalisation
    def fit_normalization(self, m, s=None) -> None:
        """Fit normalisers.  ``fit_normalization(data)`` with a TransitionData /
        ReplayBuffer (or a list, one per member), or ``fit_normalization(m, s)``
        with motor (N, n_m) and sensation (N, n_s) samples (shared by all members,
        or lists of arrays, one per member).  For datasets, motor uses m_t and m_t1
        together and sensation s_t and s_t1 together."""
        K = self.members
        if s is None:
            srcs = self._as_sources(m)
            ms, ss = [], []
            for src in srcs:
                if len(src) == 0:
                    raise LearnerDataError("cannot fit normalisation on an empty dataset")
                m_t, s_t, m_t1, s_t1 = src.arrays()
                ms.append(np.concatenate([m_t, m_t1]))
                ss.append(np.concatenate([s_t, s_t1]))
        else:
            ms = list(m) if isinstance(m, (list, tuple)) else [m] * K
            ss = list(s) if isinstance(s, (list, tuple)) else [s] * K
            if len(ms) != K or len(ss) != K:
                raise ValueError(f"need {K} motor and sensation samples, got {len(ms)} and {len(ss)}")
            for a, name, d in [(x, "m", self.motor_dim) for x in ms] + [(x, "s", self.sensation_dim) for x in ss]:
                a = np.asarray(a)
                if a.ndim != 2 or a.shape[1] != d or a.shape[0] == 0:
                    raise LearnerDataError(f"{name} must have shape (N>0, {d}), got {a.shape}")
                if not np.isfinite(a).all():
                    raise LearnerDataError(f"{name} has {int((~np.isfinite(a)).sum())} non-finite values")
        self.set_normalizers([Normalizer.fit(a) for a in ms], [Normalizer.fit(a) for a in ss])

    def set_normalizers(self, motor: Sequence[Normalizer], sensation: Sequence[Normalizer]) -> None:
        if len(motor) != self.members or len(sensation) != self.members:
            raise ValueError("need one motor and one sensation normaliser per member")
        for n in motor:
            if n.dim != self.motor_dim:
                raise ValueError(f"motor normaliser has dim {n.dim}, expected {self.motor_dim}")
        for n in sensation:
            if n.dim != self.sensation_dim:
                raise ValueError(f"sensation normaliser has dim {n.dim}, expected {self.sensation_dim}")
        self.motor_norm, self.sens_norm = list(motor), list(sensation)

        def stack(norms, attr):
            a = np.stack([getattr(n, attr) for n in norms])[:, None, :]
            return torch.tensor(a, dtype=torch.float32, device=self.device)

        self._norm_t = (stack(self.motor_norm, "centre"), stack(self.motor_norm, "scale"),
                        stack(self.sens_norm, "centre"), stack(self.sens_norm, "scale"))

    def _require_norm(self):
        if self._norm_t is None:
            raise NotReadyError("call fit_normalization(...) before training or encoding")
        return self._norm_t

    # ------------------------------------------------------------------ helpers
    def _as_sources(self, data):
        if isinstance(data, (TransitionData, ReplayBuffer)):
            data = [data]
        elif hasattr(data, "m_t") and not isinstance(data, (list, tuple)):
            data = [TransitionData.from_batch(data)]
        data = list(data)
        if len(data) != self.members:
            raise LearnerDataError(f"need {self.members} datasets (one per member), got {len(data)}")
        out = []
        for k, d in enumerate(data):
            if not isinstance(d, (TransitionData, ReplayBuffer)):
                d = TransitionData.from_batch(d)
            if d.motor_dim != self.motor_dim:
                raise LearnerDataError(f"dataset {k}: m_t has dimension {d.motor_dim}, expected {self.motor_dim}")
            if d.sensation_dim != self.sensation_dim:
                raise LearnerDataError(
                    f"dataset {k}: s_t has dimension {d.sensation_dim}, expected {self.sensation_dim}")
            out.append(d)
        return out

    def _to_tensor(self, x, name, dim):
        t = torch.as_tensor(x, dtype=torch.float32, device=self.device)
        if t.dim() == 2:
            t = t.unsqueeze(0).expand(self.members, -1, -1) if self.members > 1 else t.unsqueeze(0)
        if t.dim() != 3 or t.shape[0] != self.members or t.shape[2] != dim:
            raise LearnerDataError(f"{name} must have shape ({self.members}, B, {dim}) or (B, {dim}), got {tuple(t.shape)}")
        return t

    def lr(self) -> np.ndarray:
        return self.config.lr_at(self.member_steps)

    @property
    def active(self) -> np.ndarray:
        return ~self.stopped

    # ------------------------------------------------------------------ one step
    def step(self, batch) -> np.ndarray:
        """One Adam step on a raw (unnormalised) batch.

        ``batch``: tuple (m_t, s_t, m_t1, s_t1) or an object/dict with those
        fields; arrays (K, B, d), or (B, d) (then the same batch for every member).
        Returns the mini-batch loss per member (K,) measured before the update.
        Stopped members are evaluated but not updated."""
        if isinstance(batch, dict):
            batch = tuple(batch[k] for k in FIELDS)
        elif hasattr(batch, "m_t"):
            batch = tuple(getattr(batch, k) for k in FIELDS)
        dims = (self.motor_dim, self.sensation_dim, self.motor_dim, self.sensation_dim)
        ts = [self._to_tensor(x, n, d) for x, n, d in zip(batch, FIELDS, dims)]
        return self._step_tensors(*ts)

    def _step_tensors(self, m_t, s_t, m_t1, s_t1, normalised: bool = False) -> np.ndarray:
        mc, ms, sc, ss = self._require_norm()
        if not normalised:  # same elementwise arithmetic as the pre-normalised gather
            m_t = (m_t - mc) * ms
            m_t1 = (m_t1 - mc) * ms
            s_t = (s_t - sc) * ss
            s_t1 = (s_t1 - sc) * ss
        step_no = self.step_count + 1
        active = ~self.stopped
        if self._fused is not None:
            return self._step_fused(m_t, s_t, m_t1, s_t1, step_no, active)
        pred = self.model(m_t, s_t, m_t1)
        loss = (pred - s_t1).pow(2).sum(-1).mean(-1)  # (K,)
        losses = loss.detach().cpu().numpy().astype(np.float64)
        newly, update = self._judge(losses, step_no, active)
        if update.any():
            idx = np.flatnonzero(update)
            if update.all():
                total = loss.sum()
            else:
                total = loss[torch.as_tensor(idx, device=self.device)].sum()
            grads = torch.autograd.grad(total, self.params)
            self._adam(grads, update)
        return self._account(losses, step_no, newly, update)

    def _judge(self, losses: np.ndarray, step_no: int, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(members stopping now, members updating) from this step's losses; a non-finite loss of
        an active member raises, naming the members. Shared by both step paths."""
        bad = active & ~np.isfinite(losses)
        if bad.any():
            raise TrainingDivergedError(
                f"loss became non-finite at step {step_no} for member(s) {np.flatnonzero(bad).tolist()}",
                step=step_no, members=np.flatnonzero(bad).tolist())
        newly = active & (losses < self.config.stop_loss)
        return newly, active & ~newly

    def _account(self, losses: np.ndarray, step_no: int, newly: np.ndarray, update: np.ndarray) -> np.ndarray:
        self.member_steps[update] += 1
        self.stopped |= newly
        self.step_count = step_no
        self.last_loss = losses
        return losses

    def _step_fused(self, m_t, s_t, m_t1, s_t1, step_no: int, active: np.ndarray) -> np.ndarray:
        """The hand-written step: gradients for the members that will update, computed with the
        loss in one pass.  A member can only be found stopped by this very step's loss, so the
        gradient is computed for all active members and masked afterwards when one stops."""
        weight = None if active.all() else torch.as_tensor(active, dtype=torch.float32, device=self.device)
        loss = self._fused.loss_and_grads(m_t, s_t, m_t1, s_t1, weight)
        losses = loss.cpu().numpy().astype(np.float64)
        newly, update = self._judge(losses, step_no, active)
        if update.any():
            grads = self._fused.grads
            if not update.all():  # stopped now or before: exactly zero, as autograd leaves them
                zero = torch.as_tensor(~update, device=self.device)
                for g in grads:
                    g[zero] = 0
            self._adam(grads, update)
        return self._account(losses, step_no, newly, update)

    @torch.no_grad()
    def _adam(self, grads, update: np.ndarray) -> None:
        """Per-member Adam (same arithmetic as torch.optim.Adam, single-tensor
        path) with per-member LR / bias correction; non-updated members get zero
        weights so their parameters and moments stay bit-identical."""
        b1, b2 = self.config.adam_betas
        eps = self.config.adam_eps
        t = self.member_steps + 1
        if self.use_fused and update.all() and (t == t[0]).all():
            # common case: every member updates and all share one schedule position ->
            # PyTorch's fused Adam kernel (same update rule, one pass over memory)
            step_t = torch.tensor(float(t[0]), device=self.device)  # read-only for the kernel
            steps = [step_t] * len(self.params)
            torch._fused_adam_(self.params, list(grads), self.exp_avg, self.exp_avg_sq, [], steps,
                               lr=float(self.config.lr_at(t[0] - 1)), beta1=b1, beta2=b2,
                               weight_decay=0.0, eps=eps, amsgrad=False, maximize=False)
            return
        lr = self.config.lr_at(self.member_steps)
        u = update.astype(np.float64)
        step_size = np.where(update, lr / (1 - b1 ** t), 0.0)
        bc2_sqrt = np.sqrt(1 - b2 ** t)
        # columns: lerp weight, v factor, v add weight, step size, bc2 sqrt
        coef = np.stack([(1 - b1) * u, np.where(update, b2, 1.0), (1 - b2) * u, step_size, bc2_sqrt], 1)
        c = torch.tensor(coef, dtype=torch.float32, device=self.device).view(self.members, 5, 1, 1)
        w1, fv, wv, ssz, bc2 = c[:, 0], c[:, 1], c[:, 2], c[:, 3], c[:, 4]
        for p, g, m, v in zip(self.params, grads, self.exp_avg, self.exp_avg_sq):
            m.lerp_(g, w1)
            v.mul_(fv).addcmul_(g * wv, g)
            denom = (v.sqrt() / bc2).add_(eps)
            p.sub_(m / denom * ssz)

    # ------------------------------------------------------------------ training loop
    def _gather_fn(self, sources, normalise: bool = False):
        """gather(idx) -> the four (K, B, d) batch tensors.  Fixed datasets are loaded on the
        device once per train() call (padded to the longest); with ``normalise`` they are also
        normalised once there (the same elementwise arithmetic as per step, so the same values;
        normalisers changed inside a callback apply from the next train() call)."""
        K, B = self.members, self.config.batch_size
        if all(isinstance(s, TransitionData) for s in sources):
            n_max = max(len(s) for s in sources)
            flat = []
            norms = self._require_norm()
            centre_scale = [(norms[0], norms[1]), (norms[2], norms[3])] * 2
            for (c, sc), arrs in zip(centre_scale, zip(*(s.arrays() for s in sources))):
                d = arrs[0].shape[1]
                buf = np.zeros((K, n_max, d), np.float32)
                for k, a in enumerate(arrs):
                    buf[k, : a.shape[0]] = a
                t = torch.from_numpy(buf).to(self.device)
                if normalise:  # in place: no second copy of a large dataset
                    t.sub_(c).mul_(sc)
                flat.append(t.view(K * n_max, d))
            offs = (np.arange(K) * n_max)[:, None]
            # the fast paths copy the batch into their own buffers: one preallocated batch suffices
            outs = [torch.empty(K * B, f.shape[1], device=self.device) for f in flat] if normalise else None

            def gather(idx):
                fi = torch.from_numpy((idx + offs).reshape(-1)).to(self.device)
                if outs is None or fi.numel() != K * B:
                    return [f.index_select(0, fi).view(K, B, -1) for f in flat]
                return [torch.index_select(f, 0, fi, out=o).view(K, B, -1) for f, o in zip(flat, outs)]
        else:
            def gather(idx):
                rows = [s.take(idx[k]) for k, s in enumerate(sources)]
                return [torch.from_numpy(np.stack([r[i] for r in rows])).to(self.device) for i in range(4)]
        return gather

    def draw_indices(self, sources) -> np.ndarray:
        """(K, B) indices, uniform over each member's current dataset, from the
        member's own generator (drawn for stopped members too, so every member's
        stream depends only on the step number)."""
        B = self.config.batch_size
        return np.stack([rng.integers(0, len(s), size=B) for rng, s in zip(self.rngs, sources)])

    def train(self, data, n_steps: int | None = None, callback: Callable | None = None,
              progress: bool = True, checkpoint_path=None, checkpoint_every: int | None = None,
              eval_every: int | None = None, should_stop: Callable[[], bool] | None = None) -> np.ndarray:
        """Train for ``n_steps`` steps (default: up to config.max_steps) or until
        every member has stopped.  ``data``: TransitionData / ReplayBuffer, or a
        list of them (one per member; all members must share motor and sensation
        sizes, dataset lengths may differ).  ``callback(trainer, step, losses)``
        runs every ``eval_every`` steps (default config.eval_every).  Returns the
        last losses.  ReplayBuffers may grow between calls (or inside the
        callback); each draw is uniform over their contents at that step.
        ``should_stop()`` is asked before every step: a stop request (Ctrl-C) ends the loop
        between two steps, never inside one."""
        self._require_norm()
        sources = self._as_sources(data)
        for k, s in enumerate(sources):
            if len(s) == 0:
                raise LearnerDataError(f"dataset {k} is empty (0 transitions)")
        remaining = self.config.max_steps - self.step_count
        n_steps = remaining if n_steps is None else min(int(n_steps), remaining)
        eval_every = eval_every or self.config.eval_every
        pre = self._fused is not None and all(isinstance(s, TransitionData) for s in sources)
        gather = self._gather_fn(sources, normalise=pre)
        bar = None
        if progress and sys.stderr.isatty():
            try:
                from tqdm import tqdm
                bar = tqdm(total=n_steps, desc="train", leave=False)
            except ImportError:  # pragma: no cover
                bar = None
        t0 = time.time()
        losses = self.last_loss
        for _ in range(n_steps):
            if self.stopped.all() or (should_stop is not None and should_stop()):
                break
            idx = self.draw_indices(sources)
            losses = self._step_tensors(*gather(idx), normalised=pre)
            st = self.step_count
            if bar is not None:
                bar.update(1)
                if st % 50 == 0:
                    bar.set_postfix(loss=f"{np.nanmean(losses):.3g}")
            elif progress and st % self.config.status_every == 0:
                print(f"[sm_learner] step {st} loss mean {np.nanmean(losses):.4g} "
                      f"min {np.nanmin(losses):.4g} stopped {int(self.stopped.sum())}/{self.members} "
                      f"lr {self.lr().max():.3g} {st / max(time.time() - t0, 1e-9):.0f} it/s",
                      file=sys.stderr, flush=True)
            if callback is not None and st % eval_every == 0:
                callback(self, st, losses)
            if checkpoint_path is not None and checkpoint_every and st % checkpoint_every == 0:
                self.save(checkpoint_path)
        if bar is not None:
            bar.close()
        return losses

    # ------------------------------------------------------------------ analysis
    @torch.no_grad()
    def encode(self, motor_grid) -> np.ndarray:
        """Encode raw motor states (N, n_m) (or (K, N, n_m), one grid per member)
        with the motor normaliser applied; returns (K, N, dim_h), or (N, dim_h) for K=1."""
        mc, ms, _, _ = self._require_norm()
        m = self._to_tensor(motor_grid, "motor_grid", self.motor_dim)
        h = self.model.encode((m - mc) * ms).cpu().numpy()
        return h[0] if self.members == 1 else h

    def evaluate(self, motor_grid, positions) -> list[dict]:
        """Q_p and Q_h per member for a probe grid (positions (N, p) or (K, N, p))."""
        h = self.encode(motor_grid)
        h = h[None] if self.members == 1 else h
        return dissimilarities_many(h, positions, self._distances)

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        """Everything needed to resume exactly (tensors on CPU + plain types)."""
        if self.motor_norm is None:
            norms = None
        else:
            norms = {"motor": [n.state_dict() for n in self.motor_norm],
                     "sensation": [n.state_dict() for n in self.sens_norm]}
        return {
            "format": "sm_learner.checkpoint/1",
            "config": self.config.to_dict(),
            "motor_dim": self.motor_dim, "sensation_dim": self.sensation_dim,
            "members": self.members, "seeds": list(self.seeds),
            "model": {k: v.detach().cpu().clone() for k, v in self.model.state_dict().items()},
            "exp_avg": [t.detach().cpu().clone() for t in self.exp_avg],
            "exp_avg_sq": [t.detach().cpu().clone() for t in self.exp_avg_sq],
            "member_steps": torch.from_numpy(self.member_steps.copy()),
            "stopped": torch.from_numpy(self.stopped.copy()),
            "last_loss": torch.from_numpy(self.last_loss.astype(np.float64)),
            "step_count": int(self.step_count),
            "rng_states": json.dumps([r.bit_generator.state for r in self.rngs]),
            "normalizers": json.dumps(norms),
        }

    def load_state_dict(self, sd: dict) -> None:
        self.model.load_state_dict({k: v.to(self.device) for k, v in sd["model"].items()})
        for dst, src in zip(self.exp_avg, sd["exp_avg"]):
            dst.copy_(src.to(self.device))
        for dst, src in zip(self.exp_avg_sq, sd["exp_avg_sq"]):
            dst.copy_(src.to(self.device))
        self.member_steps = sd["member_steps"].numpy().astype(np.int64).copy()
        self.stopped = sd["stopped"].numpy().astype(bool).copy()
        self.last_loss = sd["last_loss"].numpy().astype(np.float64).copy()
        self.step_count = int(sd["step_count"])
        for r, st in zip(self.rngs, json.loads(sd["rng_states"])):
            r.bit_generator.state = st
        norms = json.loads(sd["normalizers"])
        if norms is not None:
            self.set_normalizers([Normalizer.from_state(s) for s in norms["motor"]],
                                 [Normalizer.from_state(s) for s in norms["sensation"]])

    @classmethod
    def from_state_dict(cls, sd: dict, device=None) -> "Trainer":
        tr = cls(TrainConfig.from_dict(sd["config"]), sd["motor_dim"], sd["sensation_dim"],
                 sd["members"], sd["seeds"], device=device)
        tr.load_state_dict(sd)
        return tr

    def save(self, path) -> None:
        from .checkpoint import save_checkpoint
        save_checkpoint(self, path)

    @classmethod
    def load(cls, path, device=None) -> "Trainer":
        from .checkpoint import load_checkpoint
        return load_checkpoint(path, device=device)
