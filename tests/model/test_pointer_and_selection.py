"""The read-out options and the selection the trials need: token channels, the pointing head, best_start."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from synthetic import CHANNELS, GRID, make_split

from palmcast.forecast.model import ModelConfig, ModelError, TrajectoryModel
from palmcast.forecast.train import (
    TrainConfig,
    make_dataset,
    selected_epoch,
    start_error,
    train_model,
)


def _cfg(**kw) -> ModelConfig:
    return ModelConfig(token_dim=CHANNELS, num_tokens=GRID * GRID, d_model=32, n_heads=4, n_enc_layers=1,
                       n_dec_layers=1, latent_dim=4, cvae_hidden=32, dropout=0.0, **kw)


def test_the_encoder_reads_only_the_selected_channels() -> None:
    torch.manual_seed(0)
    m = TrajectoryModel(_cfg(token_channels=[2, 5]))
    a = torch.randn(3, GRID * GRID, CHANNELS)
    b = a.clone()
    b[..., :2] += 5.0
    b[..., 5:] -= 3.0  # channels outside [2, 5) change: the encoding does not
    assert torch.equal(m.encoder(a, None), m.encoder(b, None))
    with pytest.raises(ModelError, match="token_channels"):
        _cfg(token_channels=[3, CHANNELS + 1])


def test_the_pointer_puts_the_start_where_the_scored_token_is() -> None:
    m = TrajectoryModel(_cfg(pointer=True, token_grid=[GRID, GRID]))
    first = torch.zeros(1, GRID * GRID, CHANNELS)
    first[0, GRID + 2, 0] = 1.0  # row 1, column 2
    with torch.no_grad():
        m.point.weight[0, 0] = 50.0
    off = m.pointer_start(first)[0, :2] * m.start_std[:2] + m.start_mean[:2]
    assert torch.allclose(off, torch.tensor([(2 + 0.5) / GRID, (1 + 0.5) / GRID]), atol=1e-3)
    with pytest.raises(ModelError, match="token grid"):
        _cfg(pointer=True)
    with pytest.raises(ModelError, match="blind"):
        _cfg(pointer=True, token_grid=[GRID, GRID], image=False)


def test_best_start_keeps_the_epoch_with_the_lowest_validation_start_error() -> None:
    sp, va = make_split(96, 0), make_split(24, 1)
    ds = make_dataset(sp.first, None, sp.traj, sp.valid, np.arange(96))
    val = make_dataset(va.first, None, va.traj, va.valid, np.arange(24))
    cfg = _cfg(pointer=True, token_grid=[GRID, GRID])
    model, hist = train_model(cfg, TrainConfig(epochs=4, batch_size=32, lr=2e-3, select="best_start"), ds, val)
    assert all("val_start" in r for r in hist)
    best = selected_epoch(hist, "best_start")
    assert hist[best - 1]["val_start"] == min(r["val_start"] for r in hist)
    assert start_error(model, val, 0) == pytest.approx(hist[best - 1]["val_start"])  # the kept weights
    assert hist[-1]["val_start"] < hist[0]["val_start"]  # it learns where the start is
