"""Q_p / Q_h against the paper's equation."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sm_learner.metrics import affine_projection, dissimilarities, pairwise_distances, q_h, q_p


def grid_p():
    xs, ys = np.meshgrid(np.arange(5.0), np.arange(5.0), indexing="ij")
    return np.stack([xs.ravel(), ys.ravel()], 1)


def random_affine(rng, dim_out, dim_in=2):
    a = rng.normal(size=(dim_in, dim_out))
    # keep it well conditioned (full column rank in P -> H)
    while np.linalg.svd(a, compute_uv=False).min() < 0.2:
        a = rng.normal(size=(dim_in, dim_out))
    return a, rng.normal(size=dim_out) * 3


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dim_h=st.sampled_from([2, 3, 5, 25]),
       scale=st.floats(0.01, 100.0))
def test_affine_image_gives_zero(seed, dim_h, scale):
    rng = np.random.default_rng(seed)
    p = grid_p() if seed % 2 else rng.normal(size=(40, 2))
    a, b = random_affine(rng, dim_h)
    h = scale * (p @ a) + b
    res = dissimilarities(h, p)
    assert res["Q_p"] == pytest.approx(0.0, abs=1e-9)
    assert res["Q_h"] == pytest.approx(0.0, abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(0.1, 10.0))
def test_invariant_to_rotation_scale_translation_of_h(seed, scale):
    rng = np.random.default_rng(seed)
    p = grid_p()
    h = rng.normal(size=(25, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    h2 = scale * h @ q + rng.normal(size=3) * 5
    assert q_p(h2, p) == pytest.approx(q_p(h, p), rel=1e-9, abs=1e-12)
    assert q_h(h2, p) == pytest.approx(q_h(h, p), rel=1e-9, abs=1e-12)


def test_hand_computed_small_case():
    # P: 3 points on a line 0, 1, 2 ; H: 1-D values 0, 2, 1 (a permutation, not affine).
    p = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    h = np.array([[0.0], [2.0], [1.0]])
    # H -> P: regress x on [h, 1]: h mean 1, x mean 1, cov(h,x) = ((-1)(-1)+(1)(0)+(0)(1))/3 = 1/3,
    # var(h) = 2/3 -> slope 1/2, intercept 1/2 ; projected x = 0.5, 1.5, 1.0 (y = 0)
    # D_proj offdiag: |0.5-1.5|=1, |0.5-1|=0.5, |1.5-1|=0.5 ; D_P: 1, 2, 1
    # sum over ordered pairs |diff| = 2 * (|1-1| + |0.5-2| + |0.5-1|) = 2 * 2.0 = 4 ; N^2 = 9 ; max D_P = 2
    assert q_p(h, p) == pytest.approx(4.0 / 9.0 / 2.0, abs=1e-12)
    # P -> H: regress h on [x, y, 1] (y constant, absorbed by intercept): slope cov/var = (1/3)/(2/3) = 1/2
    # projected h = 0.5, 1.0, 1.5 ; D: 0.5, 1.0, 0.5 (pairs 01, 02, 12) ; D_H: 2, 1, 1
    # sum = 2 * (1.5 + 0 + 0.5) = 4 ; /9 ; max D_H = 2
    assert q_h(h, p) == pytest.approx(4.0 / 9.0 / 2.0, abs=1e-12)


def test_hand_computed_four_points_identity_and_collapse():
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    # H collapses the second coordinate: projection of H into P maps to (x, 0.5)
    h = p[:, :1] * 3.0 + 1.0
    proj = affine_projection(h, p)
    np.testing.assert_allclose(proj, [[0, 0.5], [1, 0.5], [0, 0.5], [1, 0.5]], atol=1e-12)
    # D_proj: pairs (01)=1,(02)=0,(03)=1,(12)=1,(13)=0,(23)=1 ; D_P: 1,1,sqrt2,sqrt2,1,1
    diff = abs(1 - 1) + abs(0 - 1) + abs(1 - 2**0.5) + abs(1 - 2**0.5) + abs(0 - 1) + abs(1 - 1)
    assert q_p(h, p) == pytest.approx(2 * diff / 16 / 2**0.5, abs=1e-12)


def test_random_h_worse_than_noisy_affine():
    rng = np.random.default_rng(3)
    p = grid_p()
    a, b = random_affine(rng, 3)
    noisy = p @ a + b + rng.normal(scale=0.05, size=(25, 3))
    rand = rng.normal(size=(25, 3))
    assert q_p(rand, p) > 5 * q_p(noisy, p)
    assert q_h(rand, p) > 5 * q_h(noisy, p)
    assert q_p(noisy, p) < 0.05


def test_pairwise_distances_matches_definition():
    x = np.array([[0.0, 0.0], [3.0, 4.0]])
    np.testing.assert_allclose(pairwise_distances(x), [[0, 5], [5, 0]])


@pytest.mark.parametrize("h,p,msg", [
    (np.zeros((3, 3)), np.zeros((4, 2)), "same number"),
    (np.zeros((1, 3)), np.zeros((1, 2)), "at least 2"),
    (np.array([[np.nan, 0], [0, 0]]), np.eye(2), "non-finite"),
    (np.zeros(3), np.zeros((3, 2)), "2-D"),
])
def test_validation(h, p, msg):
    with pytest.raises(ValueError, match=msg):
        dissimilarities(h, p)


def test_float64_output():
    rng = np.random.default_rng(0)
    r = dissimilarities(rng.normal(size=(10, 3)).astype(np.float32), grid_p()[:10])
    assert isinstance(r["Q_p"], float) and isinstance(r["Q_h"], float)
