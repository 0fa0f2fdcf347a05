"""Fixtures for the features/model/train/evaluate tests: a learnable synthetic study."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from synthetic import Split, make_split  # noqa: E402


@pytest.fixture(scope="session")
def forecast_study() -> tuple[Split, Split]:
    """(train, validation) splits of a dataset where the image determines the trajectory.

    The beats-baselines test runs on whatever this returns; point it at the smoke study
    by overriding this fixture with the smoke world's features and labels.
    """
    return make_split(512, 1), make_split(128, 2)
