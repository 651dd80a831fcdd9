"""Ensemble network, per-member init, normaliser."""
import numpy as np
import pytest
import torch

from sm_learner.model import SensorimotorNet
from sm_learner.normalization import Normalizer


@pytest.mark.parametrize("activation", ["selu", "relu"])
def test_member_init_equals_solo(activation):
    big = SensorimotorNet(3, 4, dim_h=3, activation=activation, members=3, seeds=[11, 22, 33])
    for k, s in enumerate([11, 22, 33]):
        solo = SensorimotorNet(3, 4, dim_h=3, activation=activation, members=1, seeds=[s])
        for (n, pb), (_, ps) in zip(big.named_parameters(), solo.named_parameters()):
            assert torch.equal(pb[k], ps[0]), n
    a, b = list(big.parameters())[0][0], list(big.parameters())[0][1]
    assert not torch.equal(a, b)


def test_shapes_and_architecture():
    net = SensorimotorNet(3, 4, dim_h=25, members=2)
    assert net.enc.sizes == (3, 150, 100, 50, 25)
    assert net.pred.sizes == (2 * 25 + 4, 200, 150, 100, 4)
    m = torch.zeros(2, 7, 3)
    assert net.encode(m).shape == (2, 7, 25)
    assert net(m, torch.zeros(2, 7, 4), m).shape == (2, 7, 4)
    solo = SensorimotorNet(3, 4)
    assert solo.encode(torch.zeros(7, 3)).shape == (7, 3)
    assert solo(torch.zeros(7, 3), torch.zeros(7, 4), torch.zeros(7, 3)).shape == (7, 4)
    with pytest.raises(ValueError):
        net.encode(torch.zeros(7, 3))  # no member axis with K=2
    with pytest.raises(ValueError):
        SensorimotorNet(3, 4, activation="tanh")


def test_member_forward_matches_plain_mlp():
    """Each member computes the same function as an ordinary nn.Sequential siamese net."""
    net = SensorimotorNet(3, 4, members=2, seeds=[5, 6])
    k = 1

    def seq(mlp):
        layers = []
        for i, (w, b) in enumerate(zip(mlp.weights, mlp.biases)):
            lin = torch.nn.Linear(w.shape[1], w.shape[2])
            with torch.no_grad():
                lin.weight.copy_(w[k].T)
                lin.bias.copy_(b[k, 0])
            layers.append(lin)
            if i < len(mlp.weights) - 1:
                layers.append(torch.nn.SELU())
        return torch.nn.Sequential(*layers)

    enc, pred = seq(net.enc), seq(net.pred)
    g = torch.Generator().manual_seed(0)
    m_t, s_t, m_t1 = torch.randn(2, 9, 3, generator=g), torch.randn(2, 9, 4, generator=g), torch.randn(2, 9, 3, generator=g)
    want = pred(torch.cat([enc(m_t[k]), enc(m_t1[k]), s_t[k]], 1))
    torch.testing.assert_close(net(m_t, s_t, m_t1)[k], want, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(net.encode(m_t)[k], enc(m_t[k]), rtol=1e-5, atol=1e-6)


def test_selu_init_is_glorot_uniform():
    # default with SELU = Keras Dense default (glorot_uniform, zero bias), as in the paper
    net = SensorimotorNet(3, 4, members=1, seeds=[0])
    w = net.pred.weights[1][0]  # 200 -> 150
    bound = (6 / (200 + 150)) ** 0.5
    assert w.abs().max().item() <= bound and w.abs().max().item() > 0.95 * bound
    assert abs(w.std().item() - bound / 3 ** 0.5) < 0.005
    assert torch.count_nonzero(net.pred.biases[1]) == 0


def test_lecun_init_is_lecun_normal():
    net = SensorimotorNet(3, 4, members=1, seeds=[0], init="lecun")
    w = net.pred.weights[1][0]  # 200 -> 150
    assert abs(w.std().item() - (1 / 200) ** 0.5) < 0.005
    assert torch.count_nonzero(net.pred.biases[1]) == 0


def test_normalizer_span_and_constant():
    rng = np.random.default_rng(0)
    x = np.c_[rng.uniform(-5, 20, 1000), np.full(1000, 3.0), rng.normal(size=1000)]
    n = Normalizer.fit(x)
    y = n.apply(x)
    np.testing.assert_allclose(y[:, [0, 2]].min(0), -0.8, atol=1e-6)
    np.testing.assert_allclose(y[:, [0, 2]].max(0), 0.8, atol=1e-6)
    assert np.all(y[:, 1] == 0) and np.isfinite(y).all()
    n2 = Normalizer.from_state(n.state_dict())
    assert n2 == n
    np.testing.assert_allclose(n.inverse(y)[:, [0, 2]], x[:, [0, 2]], rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError):
        Normalizer.fit(np.zeros((0, 3)))
    with pytest.raises(ValueError):
        Normalizer.fit(np.array([[np.nan]]))
