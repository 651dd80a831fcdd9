"""Exploration regimes mean what the paper says; the step path equals the batch path."""
import numpy as np
import pytest

from sm_sim import REGIMES, Exploration, make_world, streams

FIELDS = ("m_t", "s_t", "m_t1", "s_t1", "translation_t", "translation_t1")


def _step_all(world, regime, seed, n_commands, block_size=100):
    e = Exploration(world, regime, seed, block_size=block_size)
    motor_rng = streams(seed).motor          # the node's own copy of the motor stream
    motors = world.sample_motor(motor_rng, n_commands)
    results = [e.step(m) for m in motors]
    e.external_motor_rng = motor_rng
    return e, motors, results


def _stack(results):
    tr = [r.transition for r in results if r.transition is not None]
    return {f: np.array([getattr(t, f) for t in tr], dtype=np.float32) for f in FIELDS}


@pytest.mark.parametrize("name", ["discrete", "arm", "arm_rgb"])
@pytest.mark.parametrize("regime", REGIMES)
def test_step_equals_collect(name, regime):
    w = make_world(name, 5)
    e = Exploration(w, regime, 5, block_size=7)
    b1 = e.collect(150)
    b2 = e.collect(90)                     # a second call continues the same sequence
    attempted = b1.attempted + b2.attempted
    es, _, results = _step_all(w, regime, 5, 2 * attempted, block_size=7)
    got = _stack(results)
    for f in FIELDS:
        want = np.concatenate([getattr(b1, f), getattr(b2, f)])
        assert np.array_equal(got[f], want), f
    assert es.counters == e.counters
    assert es.discarded == b1.discarded + b2.discarded == sum(r.discarded for r in results)
    assert np.array_equal(es.translation, e.translation)
    # both generators end in the same state, so the next draws agree as well
    assert es.external_motor_rng.bit_generator.state == e.motor_rng.bit_generator.state
    assert es.translation_rng.bit_generator.state == e.translation_rng.bit_generator.state
    # and one big collect equals the two calls
    b = Exploration(w, regime, 5, block_size=7).collect(240)
    assert np.array_equal(b.s_t1, np.concatenate([b1.s_t1, b2.s_t1]))


def test_step_result_fields():
    w = make_world("arm", 3, objects=[{"kind": "circle", "center": (3.0, 0.0), "size": 0.5}])
    e = Exploration(w, "MM", 3)
    r0 = e.step(np.zeros(3))                # tip at (3, 0): inside the circle
    assert r0.sensation is None and not r0.valid and r0.half == 0 and r0.transition is None
    r1 = e.step(np.array([np.pi, 0.0, 0.0]))
    assert r1.valid and r1.sensation.shape == (10,) and r1.half == 1
    assert r1.transition is None and r1.discarded
    assert e.counters == {"attempted": 1, "discarded": 1, "valid": 0}
    e.step(np.array([np.pi, 0.0, 0.0]))
    r3 = e.step(np.array([0.0, np.pi, 0.0]))
    assert r3.transition is not None and not r3.discarded
    np.testing.assert_array_equal(r3.transition.s_t1, r3.sensation)
    assert e.counters == {"attempted": 2, "discarded": 1, "valid": 1}


@pytest.mark.parametrize("name", ["discrete", "arm"])
def test_mm_sensation_of_a_motor_state_never_changes(name):
    w = make_world(name, 8)
    b = Exploration(w, "MM", 8).collect(4000)
    assert not b.translation_t.any() and not b.translation_t1.any()
    m = np.concatenate([b.m_t, b.m_t1]).astype(np.float64)
    s = np.concatenate([b.s_t, b.s_t1])
    ref, v = w.sense(m, np.zeros((len(m), 2)))      # m was stored as float32: tiny rounding
    assert v.all() and np.allclose(s, ref, rtol=0, atol=1e-4)
    # the same command fed again and again, between random others, gives the same sensation
    e = Exploration(w, "MM", 8)
    cand = w.sample_motor(np.random.default_rng(1), 50)
    probe = cand[np.flatnonzero(w.sense(cand, np.zeros(2))[1])[0]]     # a valid state
    others = w.sample_motor(np.random.default_rng(2), 300)
    seen = []
    for k, o in enumerate(others):
        r = e.step(probe if k % 3 == 0 else o)
        if k % 3 == 0:
            seen.append(r.sensation)
    assert seen[0] is not None and all(np.array_equal(x, seen[0]) for x in seen)
    if name == "discrete":                  # repeated lattice states: identical sensations
        _, inv = np.unique(m, axis=0, return_inverse=True)
        for k in range(inv.max() + 1):
            assert np.all(s[inv.ravel() == k] == s[inv.ravel() == k][0])


def test_mmt_translation_constant_within_blocks_and_changes_between():
    w = make_world("arm", 2)
    B = 10
    e, _, results = _step_all(w, "MMT", 2, 2 * 95, block_size=B)
    t = np.array([r.translation for r in results]).reshape(95, 2, 2)     # (pair, half, xy)
    assert np.array_equal(t[:, 0], t[:, 1])                  # never within a pair
    blocks = t[:, 0].reshape(-1)[: (95 // B) * B * 2].reshape(95 // B, B, 2)
    assert np.all(blocks == blocks[:, :1])                   # constant within each block
    firsts = t[::B, 0]
    assert np.all(np.any(np.diff(firsts, axis=0) != 0, axis=1))   # changes between blocks
    assert np.array_equal(t[90:, 0], np.repeat(t[90:91, 0], 5, axis=0))
    # the first block uses a freshly drawn translation, not zero
    assert np.any(firsts[0] != 0)
    # batch path: each translation is shared by at most B valid transitions, in runs
    b = Exploration(w, "MMT", 2, block_size=B).collect(2000)
    assert np.array_equal(b.translation_t, b.translation_t1)
    change = np.any(np.diff(b.translation_t, axis=0) != 0, axis=1)
    runs = np.diff(np.flatnonzero(np.concatenate([[True], change, [True]])))
    assert runs.max() <= B
    n_blocks = -(-b.attempted // B)
    # with translations up to the room's size many blocks keep no pair at all (a translation that
    # puts the base far outside the room discards all of them):
    # a run per block that kept one, and no more runs than blocks
    assert n_blocks * 0.15 <= len(runs) <= n_blocks, (len(runs), n_blocks)   # 28 % here (seed 2)


@pytest.mark.parametrize("name", ["discrete", "arm"])
def test_mtm_halves_see_different_translations(name):
    w = make_world(name, 4)
    b = Exploration(w, "MTM", 4).collect(3000)
    differ = np.any(b.translation_t != b.translation_t1, axis=1)
    if name == "arm":
        assert differ.all()
    else:                                 # 100 torus offsets: equal with probability 1/100
        assert differ.mean() > 0.95
    # the sensation of a motor state depends on the translation: predictive info is destroyed
    assert len(np.unique(b.translation_t, axis=0)) > (90 if name == "discrete" else 2900)


def test_mmt_block_size_default_is_100():
    w = make_world("discrete", 0)
    e, _, results = _step_all(w, "MMT", 0, 2 * 250)
    t = np.array([r.translation for r in results[::2]])
    change = np.flatnonzero(np.any(np.diff(t, axis=0) != 0, axis=1)) + 1
    assert set(change.tolist()) <= {100, 200}
    assert set(change.tolist()) >= {100}    # (a redraw can repeat an offset with prob. 1/100)


def test_collect_zero_and_progress():
    w = make_world("discrete", 0)
    e = Exploration(w, "MM", 0)
    b = e.collect(0)
    assert len(b) == 0 and b.attempted == 0 and b.s_t.shape == (0, 4)
    b = e.collect(10, progress=True)
    assert len(b) == 10


def test_collect_gives_up_when_nothing_is_valid():
    from sm_sim import SimConfigError
    # one huge circle covering the whole arm workspace, no translation: every state invalid
    w = make_world("arm", 0, objects=[{"kind": "circle", "center": (0.0, 0.0), "size": 4.0}])
    with pytest.raises(SimConfigError, match=r"^n_valid=5: no valid transition"):
        Exploration(w, "MM", 0).collect(5)


from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), regime=st.sampled_from(REGIMES), block=st.integers(1, 12),
       name=st.sampled_from(["discrete", "arm"]), n1=st.integers(0, 40), n2=st.integers(1, 40))
def test_step_equals_collect_property(seed, regime, block, name, n1, n2):
    w = make_world(name, seed)
    e = Exploration(w, regime, seed, block_size=block)
    b1, b2 = e.collect(n1), e.collect(n2)
    es, _, results = _step_all(w, regime, seed, 2 * (b1.attempted + b2.attempted), block_size=block)
    got = _stack(results)
    assert len(got["s_t"]) == n1 + n2
    for f in FIELDS:
        assert np.array_equal(got[f], np.concatenate([getattr(b1, f), getattr(b2, f)])), f
    assert es.counters == e.counters


@pytest.mark.parametrize("name", ["discrete", "arm", "arm_rgb"])
@pytest.mark.parametrize("regime", REGIMES)
def test_step_many_equals_repeated_step(name, regime):
    """The simulator node's batched path gives exactly what one command at a time gives."""
    w = make_world(name, 2)
    motors = w.sample_motor(np.random.default_rng(9), 301)   # odd: a pair straddles two batches
    one = Exploration(w, regime, 2, block_size=5)
    singles = [one.step(m) for m in motors]
    many = Exploration(w, regime, 2, block_size=5)
    batched = []
    for chunk in np.array_split(motors, [1, 40, 41, 200]):   # batches of 1, 39, 1, 159 and 101
        batched += many.step_many(chunk)
    assert many.counters == one.counters and many.commands == one.commands == 301
    for a, b in zip(singles, batched):
        assert (a.valid, a.index, a.half, a.discarded) == (b.valid, b.index, b.half, b.discarded)
        assert np.array_equal(a.translation, b.translation)
        assert (a.sensation is None) == (b.sensation is None)
        if a.sensation is not None:
            assert np.array_equal(a.sensation, b.sensation)
        assert (a.transition is None) == (b.transition is None)
        if a.transition is not None:
            for f in FIELDS:
                assert np.array_equal(getattr(a.transition, f), getattr(b.transition, f)), f


def test_step_many_rejects_a_bad_batch_whole():
    w = make_world("discrete", 0)
    e = Exploration(w, "MMT", 0)
    good = w.sample_motor(np.random.default_rng(0), 4)
    bad = good.copy()
    bad[2, 1] = np.nan
    with pytest.raises(Exception, match="motor"):
        e.step_many(bad)
    assert e.commands == 0 and e.counters == {"attempted": 0, "discarded": 0, "valid": 0}
