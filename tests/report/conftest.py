"""A hand-made trials table for every method (seeded), written as the trials stage would."""

import random
from pathlib import Path

import pytest

from palmcast.trials.design import FAILURE_MODES, TABLE3_CONFIGS, plan
from palmcast.trials.results import TrialResult, write_csv

RATES = {"uncond": 0.5, "uncond-30": 0.2, "goal": 0.4, "goal-30": 0.15, "blind": 0.45, "scene_flow": 0.1, "random": 0.05,
         "oracle": 0.95}


def make_results(trials_per_cell: int = 20, table3: int = 10, seed: int = 3) -> dict[str, list[TrialResult]]:
    """Per method, one TrialResult per planned trial, with random success and states."""
    rng = random.Random(seed)
    out = {}
    for m, p in RATES.items():
        res = []
        for s in plan(m, trials_per_cell, table3):
            ok = rng.random() < p
            if s.cell.table == "table3" and s.cell.criterion == "change":
                reached = tuple(t for t in TABLE3_CONFIGS.values() if rng.random() < 0.3)
                ok = bool(reached)
            else:
                reached = (s.task,) if ok else ()
            mode = "" if ok else rng.choice(FAILURE_MODES[:2] if s.cell.criterion == "change" else FAILURE_MODES)
            init = {"hinge": 0.0 if s.task == "open_door" else 1.2}
            fin = {"hinge": rng.uniform(0.0, 1.5) if ok else init["hinge"]}
            res.append(TrialResult(m, s.cell.table, s.cell.name, s.index, s.task, s.seed, ok, mode, reached, init, fin))
        out[m] = res
    return out


@pytest.fixture(scope="package")
def trials_dirs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """method -> a trials output directory holding trials.csv (read-only for the tests)."""
    root = tmp_path_factory.mktemp("trials")
    dirs = {}
    for m, res in make_results().items():
        d = root / m
        d.mkdir(parents=True)
        write_csv(d / "trials.csv", res)
        dirs[m] = d
    return dirs
