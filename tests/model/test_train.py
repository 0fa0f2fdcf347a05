"""Training: targets and masks, seeded subsets, determinism, resume after a kill, learning."""

from __future__ import annotations

import hashlib
import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from synthetic import make_split

from palmcast.forecast.checkpoint import checkpoint_dict
from palmcast.forecast.model import ModelConfig
from palmcast.forecast.train import (
    TrainConfig,
    TrainError,
    make_dataset,
    prepare_targets,
    selected_epoch,
    subset_rows,
    train_model,
)
from palmcast.geometry.deltas import from_deltas

HERE = Path(__file__).parent


def small_cfgs(epochs: int = 3) -> tuple[ModelConfig, TrainConfig]:
    mc = ModelConfig(token_dim=24, num_tokens=16, d_model=32, n_heads=4, n_enc_layers=1, n_dec_layers=1,
                     latent_dim=4, cvae_hidden=32, dropout=0.1)
    return mc, TrainConfig(epochs=epochs, batch_size=32, lr=2e-3)


def digest(model) -> str:
    buf = io.BytesIO()
    torch.save(checkpoint_dict(model), buf)
    return hashlib.sha256(buf.getvalue()).hexdigest()


def test_prepare_targets_masks_and_round_trip():
    sp = make_split(6, 0, missing=0.3)
    h1, deltas, mask = prepare_targets(sp.traj, sp.valid)
    assert h1.shape == (6, 8) and deltas.shape == (6, 6, 8) and mask.shape == (6, 7)
    assert np.array_equal(mask[:, 1:], sp.valid[:, 1:] & sp.valid[:, :-1])
    full = from_deltas(h1, deltas)
    assert np.allclose(full[sp.valid], sp.traj[sp.valid], atol=1e-5)  # labelled poses survive ⊖/⊕
    with pytest.raises(TrainError, match=r"\(N, T, 8\)"):
        prepare_targets(sp.traj[..., :7], sp.valid)


def test_subset_is_seeded_and_shared():
    a, b = subset_rows(100, 0.3, 0), subset_rows(100, 0.3, 0)
    assert len(a) == 30 and np.array_equal(a, b) and not np.array_equal(a, subset_rows(100, 0.3, 1))
    assert np.array_equal(subset_rows(10, 1.0, 5), np.arange(10))
    with pytest.raises(TrainError, match="fraction"):
        TrainConfig(fraction=0.0)


def test_training_is_deterministic_and_learns():
    sp = make_split(96, 0)
    ds = make_dataset(sp.first, None, sp.traj, sp.valid, np.arange(96))
    mc, tc = small_cfgs(epochs=4)
    m1, h1 = train_model(mc, tc, ds)
    m2, h2 = train_model(mc, tc, ds)
    assert digest(m1) == digest(m2) and h1 == h2
    assert h1[-1]["train_recon"] < 0.7 * h1[0]["train_recon"]


def test_best_val_returns_the_epoch_with_the_lowest_validation_loss(tmp_path, monkeypatch):
    import palmcast.forecast.train as tr

    sp, va = make_split(96, 0), make_split(24, 1)
    ds = make_dataset(sp.first, None, sp.traj, sp.valid, np.arange(96))
    val = make_dataset(va.first, None, va.traj, va.valid, np.arange(24))
    mc, tc = small_cfgs(epochs=6)
    best_cfg = TrainConfig(**{**tc.__dict__, "select": "best_val"})
    losses = iter([5.0, 4.0, 3.0, 3.5, 3.0, 6.0] * 2)  # lowest first at epoch 3 (a tie at 5 keeps 3)
    monkeypatch.setattr(tr, "evaluate_loss", lambda *a: {"loss": next(losses), "recon": 0.0, "kl": 0.0})
    saved: list[dict] = []
    save = tr._save_state
    monkeypatch.setattr(tr, "_save_state", lambda path, st: (saved.append(
        {k: v.clone() for k, v in st["model"].items()}), save(path, st)))
    m_best, h_best = train_model(mc, best_cfg, ds, val, state_path=tmp_path / "state.pt")
    assert selected_epoch(h_best, "best_val") == 3 and selected_epoch(h_best, "last") == 6
    got = m_best.state_dict()
    assert all(torch.equal(got[k], saved[2][k]) for k in got)  # epoch 3's weights
    assert not all(torch.equal(got[k], saved[5][k]) for k in got)
    m_again, _ = train_model(mc, best_cfg, ds, val, state_path=tmp_path / "state.pt")  # resumes a finished state
    assert all(torch.equal(m_again.state_dict()[k], saved[2][k]) for k in got)
    with pytest.raises(TrainError, match="best_val needs validation clips"):
        train_model(mc, best_cfg, ds, None)
    with pytest.raises(TrainError, match="select"):
        TrainConfig(select="best")


def _script(state: Path, out: Path, epochs: int) -> list[str]:
    code = f"""
import sys, time, numpy as np, torch
sys.path.insert(0, {str(HERE)!r})
from synthetic import make_split
from palmcast.forecast.checkpoint import save_checkpoint
from palmcast.forecast.train import make_dataset, train_model
from test_train import small_cfgs
sp = make_split(96, 0)
ds = make_dataset(sp.first, None, sp.traj, sp.valid, np.arange(96))
mc, tc = small_cfgs(epochs={epochs})
m, h = train_model(mc, tc, ds, state_path=__import__('pathlib').Path({str(state)!r}), log=lambda s: print(s, flush=True))
save_checkpoint(m, {str(out)!r})
"""
    return [sys.executable, "-c", code]


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_kill_and_resume_gives_the_same_checkpoint(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(HERE.parents[1])}
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    ref = tmp_path / "a" / "checkpoint.pt"  # torch.save names the archive after the file: same name
    subprocess.run(_script(tmp_path / "ref_state.pt", ref, 6), check=True, env=env, capture_output=True)
    state = tmp_path / "state.pt"
    proc = subprocess.Popen(_script(state, tmp_path / "never.pt", 6), env=env, stdout=subprocess.PIPE, text=True)
    while not state.exists():  # until the first epoch is saved (the test's timeout is the hang guard)
        assert proc.poll() is None, "the run ended before saving its state"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert state.exists() and not (tmp_path / "never.pt").exists()
    done = int(torch.load(state, weights_only=True)["epoch"])
    assert 1 <= done < 6
    out = tmp_path / "b" / "checkpoint.pt"
    res = subprocess.run(_script(state, out, 6), check=True, env=env, capture_output=True, text=True)
    assert f"resuming after epoch {done}" in res.stdout
    assert ref.read_bytes() == out.read_bytes()
