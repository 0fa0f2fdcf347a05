"""Metrics on hand-made cases, baselines, and the model-versus-baselines verdict."""

from __future__ import annotations

import numpy as np
import pytest

from palmcast.forecast import evaluate as ev
from palmcast.forecast.model import ModelConfig
from palmcast.forecast.train import TrainConfig, make_dataset, train_model

BASELINES = ("zero_motion", "random_train", "nearest_neighbours")


def _traj(n=3, t=7):
    tr = np.zeros((n, t, 8))
    tr[..., 0] = np.linspace(0.2, 0.5, t)
    tr[..., 1] = 0.4
    tr[..., 2] = 0.3
    return tr


def test_metrics_on_known_offsets():
    truth = _traj()
    valid = np.ones(truth.shape[:2], bool)
    samples = np.repeat(truth[:, None], 4, axis=1).copy()  # (3, 4, 7, 8)
    samples[:, 1:, :, 0] += 0.1  # three of four samples are 0.1 off in x
    samples[:, 2, :, 7] = np.pi / 2  # one sample also turned 90 degrees about z
    r = ev.summarize(samples, truth, valid)
    assert r["ade_best"] == pytest.approx(0.0) and r["ade_mean"] == pytest.approx(0.075)
    assert r["fde_best"] == pytest.approx(0.0) and r["start_mean"] == pytest.approx(0.075)
    assert r["rot_best_deg"] == pytest.approx(0.0) and r["rot_mean_deg"] == pytest.approx(22.5)
    assert r["spread"] == pytest.approx(np.sqrt(3 / 16) * 0.1)


def test_missing_steps_are_skipped():
    truth = _traj(1)
    valid = np.ones((1, 7), bool)
    valid[0, 6] = False
    samples = truth[:, None].copy()
    samples[0, 0, 6, 0] += 1.0  # wrong only where there is no label
    r = ev.summarize(samples, truth, valid)
    assert r["ade_best"] == pytest.approx(0.0) and r["fde_best"] == pytest.approx(0.0)
    with pytest.raises(ev.EvaluationError, match=r"\(N, K, T, 8\)"):
        ev.summarize(samples[0], truth, valid)


def test_baselines_shapes_and_behaviour():
    tr = _traj(5)
    valid = np.ones((5, 7), bool)
    z = ev.zero_motion(tr, valid, 2, 3, 0)
    assert z.shape == (2, 3, 7, 8) and np.allclose(z[:, :, 1:], z[:, :, :1])
    assert ev.random_trajectories(tr, valid, 2, 3, 0).shape == (2, 3, 7, 8)
    feats = np.eye(5)[:, None, :].repeat(2, 1)  # (5, 2, 5), clip i is "one-hot i"
    tr2 = tr.copy()
    tr2[:, :, 1] += np.arange(5)[:, None] * 0.1
    nn = ev.nearest_neighbours(ev.descriptor(feats), tr2, valid, ev.descriptor(feats[[3]]), 1)
    assert np.allclose(nn[0, 0], tr2[3])


def _fit_and_compare(train, val, k=20, epochs=40):
    ds = make_dataset(train.first, None, train.traj, train.valid, np.arange(len(train.traj)))
    mc = ModelConfig(token_dim=train.first.shape[2], num_tokens=train.first.shape[1], d_model=64, n_heads=4,
                     n_enc_layers=2, n_dec_layers=2, latent_dim=8, cvae_hidden=128, beta=0.1, dropout=0.1)
    model, _ = train_model(mc, TrainConfig(epochs=epochs, batch_size=64, lr=2e-3), ds)
    samples = model.sample_batch(val.first, None, k, 0)
    methods = {
        "model": samples,
        "zero_motion": ev.zero_motion(train.traj, train.valid, len(val.traj), k, 0),
        "random_train": ev.random_trajectories(train.traj, train.valid, len(val.traj), k, 0),
        "nearest_neighbours": ev.nearest_neighbours(ev.descriptor(train.first), train.traj, train.valid,
                                                    ev.descriptor(val.first), k),
        "noise": ev.noise_like(samples, train.traj, train.valid, 0),
    }
    return ev.compare(methods, val.traj, val.valid, val.tasks)


@pytest.fixture(scope="module")
def verdict_table(forecast_study):
    return _fit_and_compare(*forecast_study)


@pytest.mark.slow
def test_model_beats_all_baselines_on_best_of_k_ade_mean_ade_and_start(verdict_table):
    v = ev.beats(verdict_table, "model", BASELINES)
    assert all(v.values()), f"{v}\n" + ev.markdown(verdict_table, 20)
    assert "| open_door |" in ev.markdown(verdict_table, 20)


@pytest.mark.slow
def test_noise_with_the_models_spread_fails_the_verdict(verdict_table):
    assert not all(ev.beats(verdict_table, "noise", BASELINES).values()), ev.markdown(verdict_table, 20)
    assert verdict_table["noise"]["overall"]["ade_best"] > verdict_table["model"]["overall"]["ade_best"]


def test_shuffled_rows_give_every_clip_another_clips_goal():
    for n in (2, 3, 10, 39):
        p = ev.shuffled_rows(n, seed=n)
        assert sorted(p.tolist()) == list(range(n))
        assert (p != np.arange(n)).all()
        assert (p == ev.shuffled_rows(n, seed=n)).all()
    with pytest.raises(ev.EvaluationError, match="at least 2 clips"):
        ev.shuffled_rows(1, 0)


def test_goal_ablation_of_a_model_without_a_goal_changes_nothing(forecast_study):
    from palmcast.forecast.model import TrajectoryModel

    _, val = forecast_study
    torch = pytest.importorskip("torch")
    torch.manual_seed(0)
    mc = ModelConfig(token_dim=val.first.shape[2], num_tokens=val.first.shape[1], d_model=16, n_heads=2,
                     n_enc_layers=1, n_dec_layers=1, latent_dim=2, cvae_hidden=16, goal=False)
    res = ev.goal_ablation(TrajectoryModel(mc), val.first[:12], val.goal[:12], val.traj[:12], val.valid[:12], 4, 0)
    assert res["own_goal"] == res["other_goal"]
    model = TrajectoryModel(mc)
    drawn = model.sample_batch(val.first[:12], None, 4, 0)  # samples the caller already has are reused as they are
    args = (model, val.first[:12], val.goal[:12], val.traj[:12], val.valid[:12], 4, 0)
    assert ev.goal_ablation(*args, own=drawn) == ev.goal_ablation(*args)
    assert ev.goal_ablation(*args, own=drawn[:, ::-1] * 0 + 0.5)["own_goal"] != ev.goal_ablation(*args)["own_goal"]
    md = ev.goal_ablation_markdown({"validation": res})
    assert "| validation | its own | 12 |" in md and "| validation | another clip's | 12 |" in md


@pytest.mark.slow
def test_goal_ablation_shows_a_goal_model_reading_its_goal(forecast_study):
    """In the synthetic world the goal shows which handle moved: another clip's goal must hurt."""
    train, val = forecast_study
    ds = make_dataset(train.first, train.goal, train.traj, train.valid, np.arange(len(train.traj)))
    mc = ModelConfig(token_dim=train.first.shape[2], num_tokens=train.first.shape[1], d_model=64, n_heads=4,
                     n_enc_layers=2, n_dec_layers=2, latent_dim=8, cvae_hidden=128, beta=0.1, dropout=0.1, goal=True)
    model, _ = train_model(mc, TrainConfig(epochs=40, batch_size=64, lr=2e-3), ds)
    res = ev.goal_ablation(model, val.first, val.goal, val.traj, val.valid, 20, 0)
    assert res["other_goal"]["ade_mean"] > 1.2 * res["own_goal"]["ade_mean"], res
    assert res["other_goal"]["start_mean"] > res["own_goal"]["start_mean"], res
