"""Siamese sensorimotor predictive network, implemented as an ensemble.

Every layer stores the weights of K independent members stacked along a
leading axis (weight ``(K, in, out)``, bias ``(K, 1, out)``) and is evaluated
with ``torch.baddbmm``; K = 1 is one ordinary network, K > 1 trains K
independent networks in one batched computation.

Initialisation (per member, from its own ``torch.Generator`` seeded with the
member's seed, on CPU, so it does not depend on the device or on K):

* ``init="glorot"`` (default with SELU): Glorot/Xavier uniform weights
  ``U(-sqrt(6/(fan_in+fan_out)), +sqrt(6/(fan_in+fan_out)))`` and zero bias -- the default of a
  Keras ``Dense`` layer, i.e. what the paper's Keras/TensorFlow SELU networks used.  Measured on
  the discrete world (MMT, 3 world seeds, same data): Q_p 0.0102 vs 0.0171 with LeCun after
  10k steps, 0.0042 vs 0.0066 with the LR decayed over the whole run.
* ``init="lecun"``: LeCun normal weights ``N(0, 1/fan_in)`` and zero bias, the initialisation
  SELU's self-normalising property assumes (Klambauer et al. 2017); slower here.
* ``init="torch"`` (default with ReLU): PyTorch's default ``nn.Linear`` scheme,
  weight and bias ``U(-1/sqrt(fan_in), 1/sqrt(fan_in))``.

Draw order per member: for each layer of Net_enc then Net_pred, weight then
bias.  So member k of a model built with seeds ``[s0, ..., sK-1]`` is
bit-identical to a solo model built with seed ``sk``.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

ENC_HIDDEN = (150, 100, 50)
PRED_HIDDEN = (200, 150, 100)
ACTIVATIONS = {"selu": torch.selu, "relu": torch.relu}


INITS = ("lecun", "glorot", "torch")


def flops_per_model_step(motor_dim: int, sensation_dim: int, dim_h: int = 3, batch: int = 100) -> float:
    """Floating-point operations of one training step of one network: multiply-adds x 2 of every
    linear layer, forward, the weight gradient and the input gradient for all but each net's first
    layer (no input gradient is needed there); Net_enc runs on 2 x batch motor states. What sets
    the floor of a run's time on a machine (``sm-reproduce --plan``, ``scripts/bench_learner.py``)."""
    enc = (motor_dim, *ENC_HIDDEN, dim_h)
    pred = (2 * dim_h + sensation_dim, *PRED_HIDDEN, sensation_dim)
    total = 0.0
    for sizes, rows in ((enc, 2 * batch), (pred, batch)):
        for li, (i, o) in enumerate(zip(sizes[:-1], sizes[1:])):
            total += 2 * rows * i * o * (2 if li == 0 else 3)   # forward + dW (+ dX)
    return total


def _init_member(gen: torch.Generator, fan_in: int, fan_out: int, init: str):
    if init == "lecun":
        w = torch.randn(fan_in, fan_out, generator=gen) * (1.0 / math.sqrt(fan_in))
        b = torch.zeros(1, fan_out)
    elif init == "glorot":
        bound = math.sqrt(6.0 / (fan_in + fan_out))
        w = (torch.rand(fan_in, fan_out, generator=gen) * 2 - 1) * bound
        b = torch.zeros(1, fan_out)
    else:
        bound = 1.0 / math.sqrt(fan_in)
        w = (torch.rand(fan_in, fan_out, generator=gen) * 2 - 1) * bound
        b = (torch.rand(1, fan_out, generator=gen) * 2 - 1) * bound
    return w, b


class EnsembleMLP(nn.Module):
    """MLP whose layers hold K members: x (K, B, in) -> (K, B, out)."""

    def __init__(self, sizes: Sequence[int], members: int, activation: str, init: str = "lecun"):
        super().__init__()
        self.init = init
        self.sizes = tuple(int(s) for s in sizes)
        self.members = int(members)
        self.activation = activation
        self.act = ACTIVATIONS[activation]
        self.weights = nn.ParameterList(
            nn.Parameter(torch.empty(members, i, o)) for i, o in zip(self.sizes[:-1], self.sizes[1:]))
        self.biases = nn.ParameterList(
            nn.Parameter(torch.empty(members, 1, o)) for o in self.sizes[1:])

    def reset_member(self, k: int, gen: torch.Generator) -> None:
        with torch.no_grad():
            for w, b in zip(self.weights, self.biases):
                wi, bi = _init_member(gen, w.shape[1], w.shape[2], self.init)
                w[k].copy_(wi)
                b[k].copy_(bi)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = len(self.weights)
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if i < n - 1:
                x = self.act(x)
        return x


class SensorimotorNet(nn.Module):
    """Net_enc (shared, used for m_t and m_t1) + Net_pred, K members.

    Inputs may be ``(K, B, d)`` or, for K = 1, ``(B, d)`` (output then has no
    member axis either).  Inputs are expected already normalised.
    """

    def __init__(self, motor_dim: int, sensation_dim: int, dim_h: int = 3,
                 activation: str = "selu", members: int = 1,
                 seeds: Sequence[int] | None = None, init: str | None = None):
        super().__init__()
        init = init or ("glorot" if activation == "selu" else "torch")
        if init not in INITS:
            raise ValueError(f"init must be one of {INITS}, got {init!r}")
        self.init = init
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        if members < 1:
            raise ValueError(f"members must be >= 1, got {members}")
        self.motor_dim, self.sensation_dim = int(motor_dim), int(sensation_dim)
        self.dim_h, self.activation, self.members = int(dim_h), activation, int(members)
        self.enc = EnsembleMLP((motor_dim, *ENC_HIDDEN, dim_h), members, activation, init)
        self.pred = EnsembleMLP((2 * dim_h + sensation_dim, *PRED_HIDDEN, sensation_dim), members, activation, init)
        seeds = list(range(members)) if seeds is None else [int(s) for s in seeds]
        if len(seeds) != members:
            raise ValueError(f"got {len(seeds)} seeds for {members} members")
        self.seeds = seeds
        for k, s in enumerate(seeds):
            self.reset_member(k, s)

    def reset_member(self, k: int, seed: int) -> None:
        gen = torch.Generator(device="cpu").manual_seed(int(seed))
        # initialise on CPU then copy, so the values do not depend on the device
        for mlp in (self.enc, self.pred):
            dev = mlp.weights[0].device
            if dev.type != "cpu":
                for w, b in zip(mlp.weights, mlp.biases):
                    wi, bi = _init_member(gen, w.shape[1], w.shape[2], mlp.init)
                    with torch.no_grad():
                        w[k].copy_(wi.to(dev))
                        b[k].copy_(bi.to(dev))
            else:
                mlp.reset_member(k, gen)

    def _lift(self, *xs):
        squeeze = xs[0].dim() == 2
        if squeeze:
            if self.members != 1:
                raise ValueError(f"inputs without a member axis need members=1 (have {self.members})")
            xs = tuple(x.unsqueeze(0) for x in xs)
        return squeeze, xs

    def encode(self, m: torch.Tensor) -> torch.Tensor:
        squeeze, (m,) = self._lift(m)
        h = self.enc(m)
        return h.squeeze(0) if squeeze else h

    def forward(self, m_t: torch.Tensor, s_t: torch.Tensor, m_t1: torch.Tensor) -> torch.Tensor:
        squeeze, (m_t, s_t, m_t1) = self._lift(m_t, s_t, m_t1)
        b = m_t.shape[1]
        h = self.enc(torch.cat([m_t, m_t1], dim=1))  # one pass for both siamese copies
        s_pred = self.pred(torch.cat([h[:, :b], h[:, b:], s_t], dim=2))
        return s_pred.squeeze(0) if squeeze else s_pred
