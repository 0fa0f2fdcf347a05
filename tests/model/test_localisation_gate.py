"""The localisation gate: a ridge probe on frozen tokens, fitted on human clips, scored on robot views."""

from __future__ import annotations

import numpy as np
import pytest

from palmcast.probes.localisation import GateError, GateParams, Ridge, cv_alpha, gate, markdown


def _tokens(contact: np.ndarray, rng: np.random.Generator, informative: bool) -> np.ndarray:
    """(N, 4*7, 8) tokens; informative ones carry a bump at the contact's grid cell."""
    n = len(contact)
    tok = rng.normal(0, 0.2, (n, 28, 8))
    if informative:
        gx, gy = np.meshgrid((np.arange(7) + 0.5) / 7, (np.arange(4) + 0.5) / 4)
        cells = np.stack([gx.ravel(), gy.ravel()], 1)  # (28, 2)
        d2 = ((cells[None] - contact[:, None]) ** 2).sum(-1)  # (N, 28)
        tok[..., 0] += 4 * np.exp(-d2 / 0.02)
    return tok


@pytest.mark.parametrize("informative", [True, False])
def test_the_gate_passes_only_when_the_tokens_locate_the_contact(informative: bool) -> None:
    rng = np.random.default_rng(0)
    human = rng.uniform(0.15, 0.85, (150, 2))
    robot = rng.uniform(0.2, 0.8, (40, 2))
    rec = gate(_tokens(human, rng, informative), human, _tokens(robot, rng, informative), robot)
    assert rec["passed"] is informative, rec
    assert rec["constant_robot_mean_error"] > 0.1
    if informative:
        assert rec["robot_contact_error"] < 0.5 * rec["constant_robot_mean_error"]
    else:
        assert rec["gain_over_constant"] < 1.2
    assert ("passes" if informative else "FAILS") in markdown(rec)


def test_ridge_recovers_a_linear_map_and_cv_prefers_a_small_penalty_without_noise() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(60, 200))
    w = rng.normal(size=(200, 2))
    y = x @ w * 0.01 + 0.5
    assert np.allclose(Ridge(1e-6).fit(x, y).predict(x), y, atol=1e-4)
    alpha, err = cv_alpha(x, y)
    assert alpha <= 10 and err < 0.2


def test_bad_parameters_and_inputs_are_named() -> None:
    with pytest.raises(GateError, match="localisation.rows: unknown parameter"):
        GateParams.from_params({"rows": 3})
    with pytest.raises(GateError, match="min_gain"):
        GateParams.from_params({"min_gain": 0})
    with pytest.raises(GateError, match="at least 5"):
        gate(np.zeros((3, 2, 2)), np.zeros((3, 2)), np.zeros((9, 2, 2)), np.zeros((9, 2)))
