"""Policies: one seeded prior sample, the random baseline's marginals and table region."""

import numpy as np
import pytest

from palmcast.deploy.inverse_projection import CameraCalibration
from palmcast.forecast.model import ModelConfig, TrajectoryModel
from palmcast.trials.errors import TrialsError
from palmcast.trials.policies import ModelPolicy, Observation, RandomPolicy, table_region

W, H = 64, 48
K = np.array([[60.0, 0, (W - 1) / 2], [0, 60.0, (H - 1) / 2], [0, 0, 1]])


def _calib() -> CameraCalibration:
    # Camera 1 m above the base at x = 0.5, looking straight down (OpenCV z = −base z).
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.5, 0.0, 1.0]
    return CameraCalibration(K, (W, H), T)


def _obs(seed: int, goal: bool = False) -> Observation:
    rgb = np.full((H, W, 3), 100, np.uint8)
    return Observation(rgb, np.ones((H, W), np.float32), _calib(), "open_door", seed,
                       rgb if goal else None, np.ones((H, W), np.float32) if goal else None)


def test_table_region_is_where_rays_meet_the_table_rectangle():
    calib = _calib()
    full = table_region(calib, ((-1.0, 2.0), (-1.0, 1.0)))
    assert full.all()
    half = table_region(calib, ((0.5, 2.0), (-1.0, 1.0)))  # only x >= 0.5: the image's right half
    assert half[:, W // 2 + 1 :].all() and not half[:, : W // 2 - 1].any()


def _pool(n=30, t=7, seed=0):
    rng = np.random.default_rng(seed)
    traj = np.zeros((n, t, 8))
    traj[:, :, 0] = rng.uniform(0.2, 0.8, (n, 1)) + np.cumsum(rng.normal(0, 0.03, (n, t)), 1)
    traj[:, :, 1] = rng.uniform(0.2, 0.8, (n, 1)) + np.cumsum(rng.normal(0, 0.03, (n, t)), 1)
    traj[:, :, 2] = rng.uniform(0.2, 0.4, (n, 1))
    traj[:, :, 5:8] = rng.normal(0, 0.3, (n, 1, 3))
    return traj


def test_random_policy_is_seeded_and_draws_from_the_marginals():
    traj = _pool()
    valid = np.ones(traj.shape[:2], bool)
    valid[0, 3] = False  # a clip with a gap is left out of the pool
    pol = RandomPolicy(traj, valid, ((0.5, 2.0), (-1.0, 1.0)))
    a, b, c = pol.act(_obs(1)), pol.act(_obs(1)), pol.act(_obs(2))
    assert a.shape == (7, 8) and np.array_equal(a, b) and not np.array_equal(a, c)
    assert a[0, 0] * W >= W / 2 - 1  # start pixel on the allowed part of the table
    assert pol.h1_pool.shape[0] == 29
    from palmcast.geometry.deltas import to_deltas

    h1, deltas = to_deltas(a)
    for t in range(6):
        for d in (0, 1, 2):
            assert np.isclose(pol.delta_pool[:, t, d], deltas[t, d]).any()
    assert np.isclose(pol.h1_pool[:, 2], h1[2]).any()


def test_random_policy_rejects_empty_pools():
    with pytest.raises(TrialsError, match="at least one"):
        RandomPolicy(_pool(3), np.zeros((3, 7), bool), ((0, 1), (0, 1)))


def _model(goal: bool) -> TrajectoryModel:
    import torch

    torch.manual_seed(0)
    return TrajectoryModel(ModelConfig(token_dim=4, num_tokens=3, d_model=16, n_heads=2, n_enc_layers=1,
                                       n_dec_layers=1, latent_dim=4, cvae_hidden=16, goal=goal)).eval()


def _encode(backbone, images):
    return np.stack([np.full((3, 4), img.mean() / 255.0, np.float16) for img in images])


def test_model_policy_draws_one_seeded_sample():
    pol = ModelPolicy("uncond", _model(False), None, _encode)
    a, b, c = pol.act(_obs(3)), pol.act(_obs(3)), pol.act(_obs(4))
    assert a.shape == (7, 8) and np.array_equal(a, b) and not np.array_equal(a, c)
    assert not pol.needs_goal


def test_goal_model_policy_needs_the_goal_image():
    pol = ModelPolicy("goal", _model(True), None, _encode)
    assert pol.needs_goal
    assert pol.act(_obs(3, goal=True)).shape == (7, 8)
    with pytest.raises(TrialsError, match="needs a goal image"):
        pol.act(_obs(3))
