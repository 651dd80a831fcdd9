"""Trainer: solo vs batched equivalence, Adam, masking, schedule, validation, replay buffer."""
import numpy as np
import pytest
import torch

from sm_learner import (LearnerDataError, NotReadyError, ReplayBuffer, TrainConfig, Trainer,
                        TrainingDivergedError, TransitionData)
from sm_learner.toyworld import ToyDiscreteWorld

CFG = dict(batch_size=32, lr_start=1e-3, lr_end=1e-4, lr_decay_steps=20)


@pytest.fixture(scope="module")
def world():
    return ToyDiscreteWorld(0)


@pytest.fixture(scope="module")
def datasets(world):
    return [world.collect(r, 2000, seed=i) for i, r in enumerate(["MTM", "MM", "MMT"])]


def solo_run(ds, seed, steps, **cfg):
    tr = Trainer(TrainConfig(**{**CFG, **cfg}), 3, 4, seeds=[seed])
    tr.fit_normalization(ds)
    losses = [tr.train(ds, 1, progress=False)[0] for _ in range(steps)]
    return tr, np.array(losses)


def test_batched_equals_solo(datasets):
    seeds, steps = [1, 2, 3], 30
    tr = Trainer(TrainConfig(**CFG), 3, 4, members=3, seeds=seeds)
    tr.fit_normalization(datasets)
    bl = np.array([tr.train(datasets, 1, progress=False) for _ in range(steps)])
    for k, (ds, s) in enumerate(zip(datasets, seeds)):
        solo, sl = solo_run(ds, s, steps)
        np.testing.assert_allclose(bl[:, k], sl, rtol=1e-4, atol=1e-6)
        for pb, ps in zip(tr.params, solo.params):
            torch.testing.assert_close(pb[k], ps[0], rtol=1e-4, atol=1e-6)
    assert (tr.member_steps == steps).all()


def test_early_stop_masks_member(world, datasets):
    # member 1 sees constant sensations -> normalised to 0 -> its loss falls fast below stop_loss
    m = world.sample_motor(np.random.default_rng(9), 2000)
    flat = TransitionData(m, np.ones((2000, 4)), m[::-1].copy(), np.ones((2000, 4)))
    data = [datasets[0], flat, datasets[2]]
    cfg = dict(stop_loss=0.05)
    tr = Trainer(TrainConfig(**CFG, **cfg), 3, 4, members=3, seeds=[1, 2, 3])
    tr.fit_normalization(data)
    hist, snaps = [], []
    for _ in range(60):
        hist.append(tr.train(data, 1, progress=False))
        snaps.append([p[1].clone() for p in tr.params])
    hist = np.array(hist)
    assert tr.stopped.tolist() == [False, True, False]
    stop_at = int(np.argmax(hist[:, 1] < 0.05))  # step index whose loss triggered the stop
    assert tr.member_steps[1] == stop_at and tr.member_steps[0] == 60
    for later in snaps[stop_at:]:  # frozen from the triggering step on
        for a, b in zip(later, snaps[stop_at]):
            assert torch.equal(a, b)
    _, sl = solo_run(flat, 2, stop_at + 1, **cfg)
    np.testing.assert_allclose(hist[: stop_at + 1, 1], sl, rtol=1e-4, atol=1e-6)
    for k in (0, 2):
        solo, sl = solo_run(data[k], k + 1, 60, **cfg)
        np.testing.assert_allclose(hist[:, k], sl, rtol=1e-4, atol=1e-6)
        for pb, ps in zip(tr.params, solo.params):
            torch.testing.assert_close(pb[k], ps[0], rtol=1e-4, atol=1e-6)


def test_all_stopped_ends_training(datasets):
    tr = Trainer(TrainConfig(**CFG, stop_loss=1e9), 3, 4, seeds=[0])
    tr.fit_normalization(datasets[0])
    before = [p.clone() for p in tr.params]
    tr.train(datasets[0], 50, progress=False)
    assert tr.stopped.all() and tr.step_count == 1 and tr.member_steps[0] == 0
    assert all(torch.equal(a, b) for a, b in zip(before, tr.params))


def test_adam_matches_torch_adam(datasets):
    ds = datasets[1]
    tr = Trainer(TrainConfig(batch_size=50, lr_start=1e-3, lr_end=1e-3), 3, 4, seeds=[4])
    tr.fit_normalization(ds)
    plain = [p.detach().clone().requires_grad_(True) for p in tr.params]
    opt = torch.optim.Adam(plain, lr=1e-3, foreach=False)
    mc, ms, sc, ss = tr._norm_t
    rng = np.random.default_rng(0)
    for _ in range(25):
        idx = rng.integers(0, len(ds), 50)
        batch = [torch.from_numpy(a) for a in ds.take(idx)]
        tr.step(batch)
        # the same step done by hand with torch.optim.Adam on a copy of the weights
        m_t, s_t, m_t1, s_t1 = [b.unsqueeze(0) for b in batch]
        m_t, m_t1, s_t, s_t1 = (m_t - mc) * ms, (m_t1 - mc) * ms, (s_t - sc) * ss, (s_t1 - sc) * ss
        x = torch.cat([m_t, m_t1], 1)
        enc_w, pred_w = plain[:8], plain[8:]
        names = [n for n, _ in tr.model.named_parameters()]
        pw = dict(zip(names, plain))

        def mlp(pref, x):
            n = 4
            for i in range(n):
                x = torch.baddbmm(pw[f"{pref}.biases.{i}"], x, pw[f"{pref}.weights.{i}"])
                if i < n - 1:
                    x = torch.selu(x)
            return x
        h = mlp("enc", x)
        pred = mlp("pred", torch.cat([h[:, :50], h[:, 50:], s_t], 2))
        loss = (pred - s_t1).pow(2).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    for a, b in zip(tr.params, plain):
        torch.testing.assert_close(a, b.detach(), rtol=1e-4, atol=1e-6)


def test_lr_schedule():
    cfg = TrainConfig(lr_start=1e-3, lr_end=1e-5, lr_decay_steps=100)
    assert cfg.lr_at(0) == pytest.approx(1e-3)
    assert cfg.lr_at(50) == pytest.approx((1e-3 + 1e-5) / 2)
    assert cfg.lr_at(100) == pytest.approx(1e-5)
    assert cfg.lr_at(10_000) == pytest.approx(1e-5)
    d = TrainConfig()
    assert (d.batch_size, d.lr_start, d.lr_end, d.lr_decay_steps, d.max_steps, d.stop_loss, d.dim_h, d.activation) == \
        (100, 1e-3, 1e-5, 1_000_000, 2_000_000, 1e-8, 3, "selu")


def test_validation_errors(datasets):
    ds = datasets[0]
    bad = ds.s_t1.copy()
    bad[12, 1] = np.nan
    bad[30, :2] = np.inf
    with pytest.raises(LearnerDataError, match=r"s_t1 has 3 non-finite values \(first at row 12\)"):
        TransitionData(ds.m_t, ds.s_t, ds.m_t1, bad)
    with pytest.raises(LearnerDataError, match="s_t1 has 5 rows"):
        TransitionData(ds.m_t, ds.s_t, ds.m_t1, ds.s_t1[:5])
    with pytest.raises(LearnerDataError, match="m_t1 has dimension 2"):
        TransitionData(ds.m_t, ds.s_t, ds.m_t1[:, :2], ds.s_t1)
    with pytest.raises(LearnerDataError, match="empty"):
        TransitionData(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, 3)), np.zeros((0, 4)))
    tr = Trainer(TrainConfig(**CFG), 3, 4)
    with pytest.raises(NotReadyError):
        tr.train(ds, 1, progress=False)
    with pytest.raises(NotReadyError):
        tr.encode(np.zeros((4, 3)))
    wrong = TransitionData(ds.m_t, ds.s_t[:, :3], ds.m_t1, ds.s_t1[:, :3])
    with pytest.raises(LearnerDataError, match="s_t has dimension 3, expected 4"):
        tr.fit_normalization(wrong)
    tr.fit_normalization(ds)
    with pytest.raises(LearnerDataError, match="s_t has dimension 3, expected 4"):
        tr.train(wrong, 1, progress=False)
    with pytest.raises(LearnerDataError, match="empty"):
        tr.train(ReplayBuffer(10, 3, 4), 1, progress=False)
    with pytest.raises(LearnerDataError, match="need 1 datasets"):
        tr.train([ds, ds], 1, progress=False)


def test_divergence_raises_and_keeps_checkpoint(tmp_path, datasets):
    ds = datasets[2]
    tr = Trainer(TrainConfig(**CFG), 3, 4)
    tr.fit_normalization(ds)
    ck = tmp_path / "ck.pt"
    tr.train(ds, 10, progress=False, checkpoint_path=ck, checkpoint_every=5)
    with torch.no_grad():
        tr.params[3].fill_(float("nan"))
    with pytest.raises(TrainingDivergedError, match="step 11") as ei:
        tr.train(ds, 10, progress=False, checkpoint_path=ck, checkpoint_every=1)
    assert ei.value.step == 11 and ei.value.members == [0]
    back = Trainer.load(ck)
    assert back.step_count == 10
    assert all(torch.isfinite(p).all() for p in back.params)


def test_replay_buffer_fifo_and_sampling():
    buf = ReplayBuffer(5, 1, 1, seed=0)
    for i in range(3):
        buf.add([[i]], [[i]], [[i]], [[i]])
    assert len(buf) == 3
    buf.add(np.arange(3, 7)[:, None], np.arange(3, 7)[:, None], np.arange(3, 7)[:, None], np.arange(3, 7)[:, None])
    assert len(buf) == 5 and buf.total_added == 7
    np.testing.assert_array_equal(buf.arrays()[0][:, 0], [2, 3, 4, 5, 6])
    buf.add(np.arange(10, 18)[:, None], *[np.arange(10, 18)[:, None]] * 3)  # bigger than capacity
    np.testing.assert_array_equal(buf.arrays()[0][:, 0], [13, 14, 15, 16, 17])
    s = buf.sample(100)
    assert set(s[0][:, 0].tolist()) <= {13, 14, 15, 16, 17}
    with pytest.raises(LearnerDataError, match="non-finite"):
        buf.add([[np.nan]], [[0]], [[0]], [[0]])
    with pytest.raises(LearnerDataError, match="dimension"):
        buf.add([[0, 1]], [[0]], [[0]], [[0]])


def test_replay_buffer_same_path_as_dataset(datasets):
    ds = datasets[1]
    buf = ReplayBuffer(len(ds), 3, 4)
    buf.add(*ds.arrays())
    out = []
    for src in (ds, buf):
        tr = Trainer(TrainConfig(**CFG), 3, 4, seeds=[7])
        tr.fit_normalization(ds)
        out.append(np.array([tr.train(src, 1, progress=False)[0] for _ in range(15)]))
    np.testing.assert_allclose(out[0], out[1], rtol=1e-5)


def test_online_growing_buffer(world):
    buf = ReplayBuffer(3000, 3, 4, seed=1)
    warm = world.collect("MMT", 500, seed=1)
    buf.add(*warm.arrays())
    tr = Trainer(TrainConfig(**CFG), 3, 4)
    tr.fit_normalization(buf)  # normaliser fixed from the warm-up sample
    norm_before = tr.motor_norm[0].state_dict()
    for i in range(5):
        tr.train(buf, 10, progress=False)
        buf.add(*world.collect("MMT", 200, seed=10 + i).arrays())
    assert tr.step_count == 50 and len(buf) == 1500
    assert tr.motor_norm[0].state_dict() == norm_before


def test_encode_applies_normaliser(world, datasets):
    tr = Trainer(TrainConfig(**CFG), 3, 4, members=2, seeds=[0, 1])
    tr.fit_normalization(datasets[:2])
    grid, pos = world.probe_grid()
    h = tr.encode(grid)
    assert h.shape == (2, 125, 3)
    mn = tr.motor_norm[1].apply(grid)
    want = tr.model.encode(torch.from_numpy(np.stack([mn, mn])))[1].detach().numpy()
    np.testing.assert_allclose(h[1], want, rtol=1e-5, atol=1e-6)
    q = tr.evaluate(grid, pos)
    assert len(q) == 2 and set(q[0]) == {"Q_p", "Q_h"}
    solo = Trainer(TrainConfig(**CFG), 3, 4)
    solo.fit_normalization(datasets[0])
    assert solo.encode(grid).shape == (125, 3)


def test_step_accepts_numpy_and_shared_batch(datasets):
    tr = Trainer(TrainConfig(**CFG), 3, 4, members=2, seeds=[0, 1])
    tr.fit_normalization(m=np.concatenate([datasets[0].m_t, datasets[0].m_t1]),
                         s=np.concatenate([datasets[0].s_t, datasets[0].s_t1]))
    loss = tr.step(datasets[0].take(np.arange(20)))  # (B, d) -> same batch for both members
    assert loss.shape == (2,) and np.isfinite(loss).all()
    assert tr.device.type == ("cuda" if torch.cuda.is_available() else "cpu")
