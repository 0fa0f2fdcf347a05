"""Simulated trials of every method on the paper's table cells.

The light pieces are re-exported here (plan, results table, statistics); the
simulator-facing `palmcast.trials.runner` and `palmcast.trials.policies` are
imported by name, so reading a results table needs no MuJoCo.
"""

from palmcast.trials.design import (
    METHODS,
    SUITES,
    TASKS,
    Cell,
    TrialSpec,
    cell_by_key,
    plan,
    trial_seed,
)
from palmcast.trials.errors import TrialsError
from palmcast.trials.results import TrialResult, merge_csvs, read_csv, write_csv
from palmcast.trials.stats import Interval, PairedTest, mcnemar_exact, wilson

__all__ = [
    "METHODS",
    "SUITES",
    "TASKS",
    "Cell",
    "Interval",
    "PairedTest",
    "TrialResult",
    "TrialSpec",
    "TrialsError",
    "cell_by_key",
    "mcnemar_exact",
    "merge_csvs",
    "plan",
    "read_csv",
    "trial_seed",
    "wilson",
    "write_csv",
]
