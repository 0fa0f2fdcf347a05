"""Suite-wide setup: headless MuJoCo, and the repository root importable (tests share fixtures)."""

import os
import sys
from pathlib import Path

import pytest

# Before anything imports mujoco: palmcast chooses headless EGL rendering (MUJOCO_GL).
import palmcast  # noqa: E402,F401  (sets MUJOCO_GL before mujoco is imported)

ROOT = str(Path(__file__).resolve().parents[1])
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


@pytest.fixture(autouse=True)
def _environ_restored():
    """In-process `palmcast run` sets the kernel variables (palmcast.engine.kernels): no test leaks them to the next."""
    saved = dict(os.environ)
    yield
    if os.environ != saved:
        os.environ.clear()
        os.environ.update(saved)


# The longest test files, longest first (seconds on 2 loaded cores: see `--durations` in CI's log).
# scripts/test.sh hands whole files to the xdist workers in this order (--dist loadfile
# --no-loadscope-reorder), so the long ones start at once, on both workers, and the short ones
# fill in behind them; no worker is left alone at the end with a five-minute test.
LONGEST_FIRST = (
    "tests/e2e/test_smoke_study.py",  # builds the session's tiny study, then reruns in copies of it
    "tests/e2e/test_paper_profile.py",  # before Ray's: that one then waits less for the shared study
    "tests/e2e/test_ray_study.py",  # the tiny study under Ray, then compared with the shared one
    "tests/engine/test_engine_crash.py",
    "tests/deploy/test_oracle_trials.py",
    "tests/deploy/test_oracle_goal_cells.py",
    "tests/engine/test_engine_diskfull.py",
    "tests/engine/test_engine_experiments.py",
    "tests/deploy/test_deploy_probe.py",
    "tests/calibration/test_calibration_stage.py",
)


def pytest_collection_modifyitems(config, items) -> None:  # noqa: ANN001
    rank = {path: i for i, path in enumerate(LONGEST_FIRST)}
    order = {id(item): i for i, item in enumerate(items)}
    items.sort(key=lambda item: (rank.get(item.nodeid.split("::")[0], len(rank)), order[id(item)]))
