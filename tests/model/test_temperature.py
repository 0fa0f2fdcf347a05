"""The sampling temperature τ: z ~ N(0, τ² I), chosen on validation clips by the energy score."""

from __future__ import annotations

import numpy as np
import pytest

from palmcast.forecast.model import ModelConfig, ModelError, TrajectoryModel
from palmcast.forecast.temperature import energy_score, sweep
from tests.model.test_model import tiny


def test_temperature_widens_the_prior_and_one_changes_nothing(tmp_path) -> None:
    m = TrajectoryModel(tiny()).eval()
    first = np.random.default_rng(0).normal(size=(3, 4, 12)).astype(np.float32)
    base = m.sample_batch(first, None, 16, seed=3)
    assert np.array_equal(m.sample_batch(first, None, 16, seed=3, temperature=1.0), base)
    wide = m.sample_batch(first, None, 16, seed=3, temperature=3.0)
    assert wide[..., :2].std(1).mean() > base[..., :2].std(1).mean()
    m3 = TrajectoryModel(ModelConfig(**{**tiny().__dict__, "temperature": 3.0}))
    m3.load_state_dict(m.state_dict())
    assert np.array_equal(m3.eval().sample_batch(first, None, 16, seed=3), wide)  # the config's τ is the default
    for bad in (0.0, -1.0, True, "auto"):
        with pytest.raises(ModelError, match="temperature"):
            ModelConfig(**{**tiny().__dict__, "temperature": bad})


class _Gaussian:
    """Samples around the clip's mean path with spread τ·c; the labels scatter around it with 2c."""

    def __init__(self, c: float):
        self.c = c

    def sample_batch(self, first, goal, k, seed, temperature=1.0):  # noqa: ANN001, ANN201
        rng = np.random.default_rng(seed)
        n = len(first)
        out = np.zeros((n, k, 7, 8))
        out[..., :2] = 0.5 + rng.normal(0, self.c * temperature, (n, k, 1, 2))
        return out


def test_the_rule_picks_the_spread_of_the_labels() -> None:
    rng = np.random.default_rng(1)
    n, c = 400, 0.03
    truth = np.zeros((n, 7, 8))
    truth[..., :2] = 0.5 + rng.normal(0, 2 * c, (n, 1, 2))
    valid = np.ones((n, 7), bool)
    rec = sweep(_Gaussian(c), np.zeros((n, 1, 1)), None, truth, valid, k=20, seed=0)
    assert rec["chosen"] == 2.0, rec["sweep"]
    es = {r["temperature"]: r["energy_score"] for r in rec["sweep"]}
    assert es[2.0] < es[1.0] < es[0.5] and es[2.0] < es[4.0]
    spread = [r["spread"] for r in rec["sweep"]]
    assert spread == sorted(spread)  # the figure's x axis: spread grows with τ


def test_energy_score_ignores_unlabelled_steps_and_clips() -> None:
    s = np.zeros((2, 3, 4, 8))
    s[0, :, :, 0] = [[0.1], [0.2], [0.3]]
    truth = np.zeros((2, 4, 8))
    valid = np.array([[True, True, False, False], [False] * 4])
    es = energy_score(s, truth, valid)
    pairs = np.mean([0.1, 0.2, 0.1, 0.1, 0.2, 0.1])  # |x_i - x_j| over i != j
    assert np.isclose(es[0], 0.2 - 0.5 * pairs) and np.isnan(es[1])
