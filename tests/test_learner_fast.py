"""Fast Trainer paths against straightforward references.

* a reference written here (per member: autograd on baddbmm/SELU layers + torch.optim.Adam with
  the linear LR schedule, batches from the member's own sampling stream) over 300 steps;
* the ATen fallback of the hand-written backward is bit-identical to the autograd path;
* the C kernels against ATen's SELU / ReLU and their derivatives;
* Q_p / Q_h against the full-matrix formulation the metrics module had before (to 1e-9);
* CUDA against CPU (skipped without a GPU).
"""
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from sm_learner import TrainConfig, Trainer, cpu_kernels
from sm_learner.fused import FusedStep
from sm_learner.metrics import DistanceCache, affine_projection, dissimilarities
from sm_learner.model import SensorimotorNet
from sm_learner.toyworld import ToyDiscreteWorld

STEPS = 300
CFG = dict(batch_size=100, lr_start=1e-3, lr_end=1e-4, lr_decay_steps=STEPS)
HAVE_KERNELS = cpu_kernels.load() is not None


@pytest.fixture(scope="module")
def datasets():
    return [ToyDiscreteWorld(k).collect(r, 3000, seed=k) for k, r in enumerate(["MTM", "MM", "MMT"])]


def reference_run(tr: Trainer, datasets, steps: int, activation: str = "selu", snap: int = 50):
    """The straightforward implementation: one autograd network and one torch.optim.Adam per
    member, weights copied from the trainer's fresh init, the same batches (the member's own
    sampling stream), LR set each step from the schedule.  Returns losses (steps, K) and the
    parameters after ``snap`` steps."""
    cfg = tr.config
    act = torch.selu if activation == "selu" else torch.relu
    names = [n for n, _ in tr.model.named_parameters()]
    mc, ms, sc, ss = tr._norm_t
    rngs = [np.random.Generator(np.random.PCG64([s & 0xFFFFFFFF, 0x5EED])) for s in tr.seeds]
    members = []
    for k in range(tr.members):
        ps = {n: p[k:k + 1].detach().clone().requires_grad_(True) for n, p in zip(names, tr.params)}
        members.append((ps, torch.optim.Adam(list(ps.values()), lr=cfg.lr_start, betas=cfg.adam_betas,
                                             eps=cfg.adam_eps, foreach=False)))

    def mlp(ps, pref, x):
        n = sum(1 for name in ps if name.startswith(f"{pref}.weights."))
        for i in range(n):
            x = torch.baddbmm(ps[f"{pref}.biases.{i}"], x, ps[f"{pref}.weights.{i}"])
            if i < n - 1:
                x = act(x)
        return x

    losses = np.zeros((steps, tr.members))
    snapshot = None
    for t in range(steps):
        if t == snap:
            snapshot = [torch.cat([members[k][0][n].detach() for k in range(tr.members)]) for n in names]
        for k, ((ps, opt), ds, rng) in enumerate(zip(members, datasets, rngs)):
            idx = rng.integers(0, len(ds), size=cfg.batch_size)
            m_t, s_t, m_t1, s_t1 = (torch.from_numpy(a)[None] for a in ds.take(idx))
            m_t, m_t1 = (m_t - mc[k]) * ms[k], (m_t1 - mc[k]) * ms[k]
            s_t, s_t1 = (s_t - sc[k]) * ss[k], (s_t1 - sc[k]) * ss[k]
            b = m_t.shape[1]
            h = mlp(ps, "enc", torch.cat([m_t, m_t1], 1))
            pred = mlp(ps, "pred", torch.cat([h[:, :b], h[:, b:], s_t], 2))
            loss = (pred - s_t1).pow(2).sum(-1).mean()
            for g in opt.param_groups:
                g["lr"] = float(cfg.lr_at(t))
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses[t, k] = loss.item()
    return losses, snapshot


def trainer_run(datasets, steps, step_impl, activation="selu", seeds=(3, 4, 5)):
    tr = Trainer(TrainConfig(**CFG, activation=activation), 3, 4, members=len(seeds), seeds=list(seeds),
                 step_impl=step_impl)
    tr.fit_normalization(datasets)
    return tr


def _curve(tr, datasets, steps, snap=50):
    losses, snapshot = [], None
    for t in range(steps):
        if t == snap:
            snapshot = [p.detach().clone() for p in tr.params]
        losses.append(tr.train(datasets, 1, progress=False))
    return np.array(losses), snapshot


@pytest.mark.parametrize("activation", ["selu", "relu"])
def test_fast_trainer_matches_reference_over_300_steps(datasets, activation):
    """Float noise (summation order, a few ulps in SELU) is amplified by training: after ~100
    steps even the original autograd Trainer is up to ~2.5 % per step away from the per-member
    reference.  So: tight agreement while the noise is small (first 50 steps, parameters at
    step 50), the same curve in 50-step means over all 300, and a per-step gap inside the
    envelope that the autograd Trainer itself shows."""
    ref_tr = trainer_run(datasets, STEPS, "autograd", activation)
    ref_losses, ref_params = reference_run(ref_tr, datasets, STEPS, activation)
    envelope, _ = _curve(ref_tr, datasets, STEPS)          # the original autograd path
    tr = trainer_run(datasets, STEPS, "auto", activation)
    assert tr.step_impl == ("fused" if HAVE_KERNELS else "aten")
    losses, params = _curve(tr, datasets, STEPS)
    np.testing.assert_allclose(losses[:50], ref_losses[:50], rtol=1e-4)
    for p, q in zip(params, ref_params):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5)
    win = lambda a: a.reshape(-1, 50, a.shape[1]).mean(1)  # noqa: E731
    np.testing.assert_allclose(win(losses), win(ref_losses), rtol=1e-2)
    gap = (np.abs(losses - ref_losses) / ref_losses).max()
    noise = (np.abs(envelope - ref_losses) / ref_losses).max()
    assert gap <= 3 * noise + 1e-4, (gap, noise)
    assert (losses[-50:, 1:].mean(0) < 0.8 * losses[:5, 1:].mean(0)).all()  # MM, MMT learned
    assert (tr.member_steps == STEPS).all()


def test_aten_fallback_is_bit_identical_to_autograd(datasets):
    runs = []
    for impl in ("autograd", "aten"):
        tr = trainer_run(datasets, 100, impl)
        runs.append((np.array([tr.train(datasets, 1, progress=False) for _ in range(100)]), tr))
    (la, ta), (lb, tb) = runs
    assert tb.step_impl == "aten"
    np.testing.assert_array_equal(la, lb)
    for p, q in zip(ta.params, tb.params):
        assert torch.equal(p, q)
    for p, q in zip(ta.exp_avg_sq, tb.exp_avg_sq):
        assert torch.equal(p, q)


def test_fused_early_stop_matches_autograd(datasets):
    """A member that stops on a step's loss gets no update from that step on (fused path)."""
    cfg = dict(CFG, stop_loss=0.05)
    out = []
    for impl in ("autograd", "auto"):
        tr = Trainer(TrainConfig(**cfg), 3, 4, members=3, seeds=[1, 2, 3], step_impl=impl)
        tr.fit_normalization(datasets)
        out.append((np.array([tr.train(datasets, 1, progress=False) for _ in range(150)]), tr))
    (la, ta), (lb, tb) = out
    assert ta.stopped.tolist() == tb.stopped.tolist() and ta.stopped.any() and not ta.stopped.all()
    np.testing.assert_array_equal(ta.member_steps, tb.member_steps)
    np.testing.assert_allclose(la[:30], lb[:30], rtol=1e-4)
    np.testing.assert_allclose(la[:50], lb[:50], rtol=5e-3)
    k = int(np.flatnonzero(tb.stopped)[0])
    stop_at = int(tb.member_steps[k])
    assert lb[stop_at, k] < 0.05 and (lb[:stop_at, k] >= 0.05).all()


@pytest.mark.skipif(not HAVE_KERNELS, reason=f"C kernels unavailable: {cpu_kernels.reason()}")
def test_kernels_match_aten():
    lib = cpu_kernels.load()
    z = torch.cat([torch.linspace(-100, 5, 20_000), torch.tensor([0.0, -0.0, 1e-8, -1e-8, -0.5, -0.49999, 87, -87])])
    z = z.view(1, 4, -1).contiguous()
    b = torch.zeros(1, 1, z.shape[2])
    for act, fn in (("selu", torch.selu), ("relu", torch.relu), (None, lambda x: x)):
        y = z.clone()
        cpu_kernels.bias_act_(lib, y, b, act)
        want = fn(z.double())
        err = (y.double() - want).abs() / want.abs().clamp_min(1e-30)
        assert err.max() < 5e-7, act  # a few float32 ulps against the exact value
        g0 = torch.randn_like(z)
        g, db = g0.clone(), torch.empty(1, 1, z.shape[2])
        cpu_kernels.act_grad_bias_(lib, g, fn(z), db, act)
        if act == "selu":
            want_g = torch.ops.aten.elu_backward(g0, cpu_kernels.SELU_ALPHA, cpu_kernels.SELU_SCALE, 1.0, False, z)
        elif act == "relu":
            want_g = torch.ops.aten.threshold_backward(g0, torch.relu(z), 0.0)
        else:
            want_g = g0
        torch.testing.assert_close(g, want_g, rtol=1e-6, atol=1e-6)
        torch.testing.assert_close(db, want_g.sum(1, keepdim=True), rtol=1e-5, atol=1e-5)
    x, w, bb = torch.randn(3, 50, 3), torch.randn(3, 3, 40), torch.randn(3, 1, 40)
    out = torch.empty(3, 50, 40)
    cpu_kernels.thin_act(lib, x, w, bb, out, "selu")
    torch.testing.assert_close(out, torch.selu(torch.baddbmm(bb, x, w)), rtol=1e-5, atol=1e-6)


def test_fused_gradients_match_autograd_one_step():
    net = SensorimotorNet(3, 10, dim_h=25, members=2, seeds=[0, 1])
    x = [torch.rand(2, 37, d) * 1.6 - 0.8 for d in (3, 10, 3, 10)]
    pred = net(x[0], x[1], x[2])
    loss = (pred - x[3]).pow(2).sum(-1).mean(-1)
    want = torch.autograd.grad(loss[1], list(net.parameters()))  # member 0 frozen
    for use_kernels in (False, True):
        fs = FusedStep(net, use_kernels=use_kernels)
        got = fs.loss_and_grads(*x, torch.tensor([0.0, 1.0]))
        torch.testing.assert_close(got, loss.detach(), rtol=1e-6, atol=1e-7)
        for a, b in zip(fs.grads, want):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
        assert all((g[0] == 0).all() for g in fs.grads)


def test_fallback_without_kernels_says_so(tmp_path):
    code = ("from sm_learner import Trainer, TrainConfig\n"
            "tr = Trainer(TrainConfig(), 3, 4)\nprint(tr.step_impl)\n")
    env = dict(os.environ, SM_LEARNER_KERNELS="0")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "aten"
    assert "trainer step: hand-written backward, ATen ops (disabled by SM_LEARNER_KERNELS=0)" in r.stderr


def test_thread_policy(monkeypatch):
    from sm_learner import device
    before = torch.get_num_threads()
    try:
        assert device.apply_thread_policy(1) == 1
        monkeypatch.setattr(device, "_STARTUP_THREADS", 4)
        torch.set_num_threads(2)          # chosen by the process: kept
        assert device.apply_thread_policy(None) == 2
    finally:
        torch.set_num_threads(before)


# ------------------------------------------------------------------------------ metrics
def reference_q(source, target) -> float:
    """The metrics module's previous formulation: full N x N matrices, numpy mean."""
    def pd(x):
        diff = x[:, None, :] - x[None, :, :]
        return np.sqrt((diff * diff).sum(-1))
    proj = affine_projection(source, target)
    d_proj, d_tgt = pd(proj), pd(np.asarray(target, np.float64))
    return float(np.abs(d_proj - d_tgt).mean() / d_tgt.max())


@pytest.mark.parametrize("dim_h", [3, 25])
def test_q_values_match_full_matrix_reference(dim_h):
    rng = np.random.default_rng(dim_h)
    k = -np.pi + 2 * np.pi * np.arange(8) / 8
    m = np.stack([g.ravel() for g in np.meshgrid(k, k, k, indexing="ij")], 1)   # the arm's 512 states
    a = np.cumsum(m, 1)
    p = np.stack([np.cos(a).sum(1), np.sin(a).sum(1)], 1)                      # planar 3-link tips
    cache = DistanceCache()
    for trial in range(4):
        h = np.tanh(m @ rng.normal(size=(3, dim_h)) + rng.normal(size=dim_h) * 0.1 * trial).astype(np.float32)
        for c in (None, cache):
            q = dissimilarities(h, p, cache=c)
            assert abs(q["Q_p"] - reference_q(h.astype(np.float64), p)) < 1e-9
            assert abs(q["Q_h"] - reference_q(p, h.astype(np.float64))) < 1e-9
    assert len(cache._store) == 1  # D^P computed once for the fixed grid


def test_trainer_evaluate_matches_reference(datasets):
    tr = trainer_run(datasets, 0, "auto")
    tr.train(datasets, 30, progress=False)
    grid, pos = ToyDiscreteWorld(0).probe_grid()
    h = tr.encode(grid)
    for _ in range(2):  # second call served from the cache
        qs = tr.evaluate(grid, pos)
        for k, q in enumerate(qs):
            assert abs(q["Q_p"] - reference_q(h[k].astype(np.float64), pos)) < 1e-9
            assert abs(q["Q_h"] - reference_q(pos, h[k].astype(np.float64))) < 1e-9


# ------------------------------------------------------------------------------ CUDA
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("step_impl", ["auto", "aten"])
def test_cuda_matches_cpu(datasets, step_impl):
    out = []
    for dev, impl in (("cpu", "auto"), ("cuda", step_impl)):
        tr = Trainer(TrainConfig(**CFG), 3, 4, members=3, seeds=[3, 4, 5], device=dev, step_impl=impl)
        tr.fit_normalization(datasets)
        out.append((np.array([tr.train(datasets, 1, progress=False) for _ in range(STEPS)]), tr))
    (lc, tc), (lg, tg) = out
    assert tg.device.type == "cuda"
    np.testing.assert_allclose(lg, lc, rtol=2e-3, atol=1e-6)
    for p, q in zip(tc.params, tg.params):
        torch.testing.assert_close(q.cpu(), p, rtol=2e-3, atol=2e-4)
