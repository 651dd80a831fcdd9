"""Checkpoints: exact resume, corrupt files, interrupted saves."""
import numpy as np
import pytest
import torch

from sm_learner import CheckpointError, TrainConfig, Trainer
from sm_learner import checkpoint as ckmod
from sm_learner.toyworld import ToyDiscreteWorld

CFG = TrainConfig(batch_size=32, lr_start=1e-3, lr_end=1e-4, lr_decay_steps=30)


@pytest.fixture(scope="module")
def data():
    w = ToyDiscreteWorld(1)
    return [w.collect("MMT", 1500, seed=1), w.collect("MM", 1500, seed=2)]


def make(data):
    tr = Trainer(CFG, 3, 4, members=2, seeds=[5, 6])
    tr.fit_normalization(data)
    return tr


def test_resume_is_identical(tmp_path, data):
    n = 40
    ref = make(data)
    ref_losses = [ref.train(data, 1, progress=False) for _ in range(n)]
    run = make(data)
    losses = [run.train(data, 1, progress=False) for _ in range(n // 2)]
    ck = tmp_path / "run" / "ck.pt"
    run.save(ck)
    del run
    back = Trainer.load(ck)
    assert back.step_count == n // 2
    losses += [back.train(data, 1, progress=False) for _ in range(n - n // 2)]
    np.testing.assert_allclose(np.array(losses), np.array(ref_losses), rtol=1e-6, atol=0)
    for a, b in zip(back.params, ref.params):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=0)
    for a, b in zip(back.exp_avg_sq, ref.exp_avg_sq):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=0)
    assert back.motor_norm == ref.motor_norm and back.sens_norm == ref.sens_norm
    assert back.config == ref.config and back.seeds == [5, 6]


def test_checkpoint_keeps_stopped_mask_and_rng(tmp_path, data):
    tr = make(data)
    tr.train(data, 3, progress=False)
    tr.stopped[1] = True
    tr.save(tmp_path / "a.pt")
    back = Trainer.load(tmp_path / "a.pt")
    assert back.stopped.tolist() == [False, True]
    assert [r.bit_generator.state for r in back.rngs] == [r.bit_generator.state for r in tr.rngs]
    raw = torch.load(tmp_path / "a.pt", weights_only=True)  # safe loader accepts it
    assert raw["format"] == "sm_learner.checkpoint/1"


def test_corrupt_and_truncated_raise(tmp_path, data):
    tr = make(data)
    ck = tmp_path / "ck.pt"
    tr.save(ck)
    blob = ck.read_bytes()
    (tmp_path / "trunc.pt").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        Trainer.load(tmp_path / "trunc.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        Trainer.load(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match="does not exist"):
        Trainer.load(tmp_path / "missing.pt")
    torch.save({"format": "sm_learner.checkpoint/1"}, tmp_path / "partial.pt")
    with pytest.raises(CheckpointError, match="lacks fields"):
        Trainer.load(tmp_path / "partial.pt")


def test_interrupted_save_leaves_old_checkpoint(tmp_path, data, monkeypatch):
    tr = make(data)
    ck = tmp_path / "ck.pt"
    tr.save(ck)
    good = ck.read_bytes()
    tr.train(data, 5, progress=False)

    def broken_save(obj, f):
        f.write(b"PK\x03\x04 half written")
        raise KeyboardInterrupt("power cut")

    monkeypatch.setattr(ckmod.torch, "save", broken_save)
    with pytest.raises(KeyboardInterrupt):
        tr.save(ck)
    monkeypatch.undo()
    assert ck.read_bytes() == good
    assert list(tmp_path.iterdir()) == [ck]  # temp file cleaned up
    assert Trainer.load(ck).step_count == 0
