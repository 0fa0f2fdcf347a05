"""The trajectory model: config validation, causality, sampling, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from palmcast.forecast.checkpoint import (
    load_checkpoint,
    save_checkpoint,
)
from palmcast.forecast.model import (
    ModelConfig,
    ModelError,
    TrajectoryModel,
)


def tiny(goal: bool = False) -> ModelConfig:
    return ModelConfig(token_dim=12, num_tokens=4, d_model=32, n_heads=4, n_enc_layers=1, n_dec_layers=1,
                       latent_dim=4, cvae_hidden=32, goal=goal)


@pytest.mark.parametrize("bad,match", [
    ({"d_model": 30}, "divisible by n_heads"), ({"horizon": 1}, "horizon"), ({"dropout": 1.5}, "dropout"),
    ({"beta": -1.0}, "beta"), ({"n_heads": 0}, "n_heads"), ({"goal": "yes"}, "goal"), ({"image": 0}, "image"),
])
def test_config_validation_names_field(bad, match):
    with pytest.raises(ModelError, match=match):
        ModelConfig(**{**tiny().__dict__, **bad})
    with pytest.raises(ModelError, match="unknown model config keys"):
        ModelConfig.from_dict({**tiny().__dict__, "width": 3})


def test_loss_is_recon_plus_beta_kl_and_masked():
    torch.manual_seed(0)
    m = TrajectoryModel(tiny())
    f = torch.randn(3, 4, 12)
    u = torch.randn(3, 7, 8)
    mask = torch.ones(3, 7, dtype=torch.bool)
    torch.manual_seed(1)
    out = m(f, None, u, mask)
    assert torch.isclose(out["loss"], out["recon"] + m.cfg.beta * out["kl"])
    assert out["kl"] > 0
    torch.manual_seed(1)
    none = m(f, None, u, torch.zeros_like(mask))
    assert float(none["loss"].detach()) == 0.0  # nothing labelled, nothing to learn


def test_decoder_is_causal():
    """z^d_t must not depend on actions at or after t (teacher forcing would leak them)."""
    torch.manual_seed(0)
    m = TrajectoryModel(tiny()).eval()
    ze = m.encoder(torch.randn(1, 4, 12), None)
    prev = torch.randn(1, 6, 8)
    a = m.decoder(prev, ze)
    prev2 = prev.clone()
    prev2[:, 3:] += 5.0
    b = m.decoder(prev2, ze)
    assert torch.allclose(a[:, :4], b[:, :4], atol=1e-6)
    assert not torch.allclose(a[:, 4:], b[:, 4:])


def test_sample_shapes_seeds_and_goal_requirement():
    torch.manual_seed(0)
    m = TrajectoryModel(tiny(goal=True))
    f = np.random.default_rng(0).normal(size=(4, 12)).astype(np.float16)
    s1 = m.sample(f, f, num_samples=5, seed=3)
    s2 = m.sample(f, f, num_samples=5, seed=3)
    s3 = m.sample(f, f, num_samples=5, seed=4)
    assert s1.shape == (5, 7, 8) and np.array_equal(s1, s2) and not np.array_equal(s1, s3)
    assert np.all(s1[..., 2] > 0)  # scale composes multiplicatively: stays positive
    with pytest.raises(ModelError, match="goal"):
        m.sample(f, None, num_samples=2)
    with pytest.raises(ModelError, match="first tokens"):
        m.sample(np.zeros((5, 12)), np.zeros((5, 12)))


@pytest.mark.parametrize("goal", [False, True])
def test_a_blind_model_never_sees_the_image(goal):
    """`image: false`: samples and loss are the same whatever the tokens (and whatever the goal's);
    the same weights with the image on do depend on them."""
    torch.manual_seed(0)
    blind = TrajectoryModel(ModelConfig(**{**tiny(goal).__dict__, "image": False}))
    seeing = TrajectoryModel(tiny(goal))
    seeing.load_state_dict(blind.state_dict())
    rng = np.random.default_rng(0)
    a, b = (rng.normal(size=(4, 12)).astype(np.float16) for _ in range(2))
    ga, gb = (a, b) if goal else (None, None)
    assert np.array_equal(blind.sample(a, ga, num_samples=3, seed=1), blind.sample(b, gb, num_samples=3, seed=1))
    assert not np.array_equal(seeing.sample(a, ga, num_samples=3, seed=1), seeing.sample(b, gb, num_samples=3, seed=1))
    u, mask = torch.randn(1, 7, 8), torch.ones(1, 7, dtype=torch.bool)
    fa, fb = torch.as_tensor(a[None], dtype=torch.float32), torch.as_tensor(b[None], dtype=torch.float32)
    blind.eval()
    torch.manual_seed(2)
    la = blind(fa, fa if goal else None, u, mask)["recon"]
    torch.manual_seed(2)
    lb = blind(fb, fb if goal else None, u, mask)["recon"]
    assert torch.equal(la, lb)


def test_checkpoint_round_trip_weights_only(tmp_path):
    torch.manual_seed(0)
    m = TrajectoryModel(tiny())
    m.delta_std.fill_(0.5)
    save_checkpoint(m, tmp_path / "checkpoint.pt")
    raw = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert isinstance(raw["config"], dict) and raw["config"]["d_model"] == 32
    back = load_checkpoint(tmp_path / "checkpoint.pt")
    f = np.ones((4, 12), np.float32)
    assert np.array_equal(m.sample(f, num_samples=3, seed=1), back.sample(f, num_samples=3, seed=1))
    torch.save({"format": "other"}, tmp_path / "bad.pt")
    with pytest.raises(ModelError, match="bad.pt"):
        load_checkpoint(tmp_path / "bad.pt")


def test_free_bits_floor_the_kl_term_but_not_the_reported_kl():
    """With free_bits, each latent dim's batch-mean KL per step is penalised only above the floor."""
    torch.manual_seed(0)
    m = TrajectoryModel(ModelConfig(**{**tiny().__dict__, "free_bits": 1e6}))
    f, u = torch.randn(3, 4, 12), torch.randn(3, 7, 8)
    mask = torch.ones(3, 7, dtype=torch.bool)
    mask[0, 4:] = False
    torch.manual_seed(1)
    out = m(f, None, u, mask)
    # every (step, dim) sits below a huge floor: the KL term is the floor times labelled (clip, step, dim)s
    floor = 1e6 * float(mask.sum()) * m.cfg.latent_dim / 3
    assert torch.isclose(out["loss"], out["recon"] + m.cfg.beta * torch.tensor(floor), rtol=1e-5)
    m0 = TrajectoryModel(tiny())
    m0.load_state_dict(m.state_dict())
    torch.manual_seed(1)
    ref = m0(f, None, u, mask)
    assert torch.isclose(ref["kl"], out["kl"]) and torch.isclose(ref["recon"], out["recon"])
    with pytest.raises(ModelError, match="free_bits"):
        ModelConfig(**{**tiny().__dict__, "free_bits": -0.1})


def test_recon_weights_scale_each_pose_dim_and_are_validated():
    torch.manual_seed(0)
    f, u = torch.randn(2, 4, 12), torch.randn(2, 7, 8)
    mask = torch.ones(2, 7, dtype=torch.bool)
    m1 = TrajectoryModel(tiny())
    w = [1.0, 1.0] + [0.0] * 6
    mw = TrajectoryModel(ModelConfig(**{**tiny().__dict__, "recon_weights": w}))
    mw.load_state_dict(m1.state_dict())
    torch.manual_seed(1)
    full = m1(f, None, u, mask)
    torch.manual_seed(1)
    xy = mw(f, None, u, mask)
    assert torch.isclose(full["kl"], xy["kl"]) and 0 < float(xy["recon"].detach()) < float(full["recon"].detach())
    for bad in ([1.0] * 7, [-1.0] + [1.0] * 7, [0.0] * 8):
        with pytest.raises(ModelError, match="recon_weights"):
            ModelConfig(**{**tiny().__dict__, "recon_weights": bad})


def test_posterior_future_sees_only_steps_from_t_on():
    """With posterior_future, q(z_t | .) reads u_t .. u_T: changing u_5 moves q at t <= 5 only."""
    torch.manual_seed(0)
    m = TrajectoryModel(ModelConfig(**{**tiny().__dict__, "posterior_future": True})).eval()
    ze = m.encoder(torch.randn(1, 4, 12), None)
    u = torch.randn(1, 7, 8)
    zd = m.decoder(u[:, :-1], ze).detach()

    def q(uu):
        return m.head.posterior(zd, m.posterior_input(uu))[0]

    u2 = u.clone()
    u2[:, 5] += 3.0
    a, b = q(u), q(u2)
    assert not torch.allclose(a[:, :6], b[:, :6]) and torch.allclose(a[:, 6:], b[:, 6:])
    s = m.sample(np.zeros((4, 12), np.float32), num_samples=3, seed=0)
    assert s.shape == (3, 7, 8) and np.all(np.isfinite(s))
