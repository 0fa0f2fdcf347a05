"""The report's headline figures as stage metrics (``palmcast runs``, ``diff``, sweep comparisons).

Per method: successes over its paired trials against the random baseline on the
tables it is compared on (``<method>.successes`` / ``<method>.trials``: a success
rate the engine shows as k/n with a Wilson interval), the random baseline's
successes on the same trials, the one-sided exact McNemar p and the cells whose
intervals separate; for ``uncond`` and ``goal``, the blind ablation's successes on the same
trials and the p that the method beats it (``<method>.blind_successes``, ``<method>.p_vs_blind``);
per learned variant the best-of-K and mean ADE of its samples.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from palmcast.report.tables import (
    COMPARISONS,
    RANDOM_COMPARISONS,
    Row,
    count_cell,
    paired_comparison,
    pooled,
)
from palmcast.trials.design import TABLE1, TABLE2


def headline_metrics(rows: Sequence[Row], metrics: Mapping[str, Mapping[str, Any]]) -> dict[str, float | int]:
    """The figures a reader compares across runs (flat ``name -> number``)."""
    out: dict[str, float | int] = {}
    for m, cells in RANDOM_COMPARISONS:
        c = paired_comparison(rows, m, "random", cells)
        if not c.n_pairs:
            continue
        out.update({f"{m}.successes": c.method_successes, f"{m}.trials": c.n_pairs,
                    f"{m}.random_successes": c.baseline_successes, f"{m}.p_vs_random": c.p_value,
                    f"{m}.cells_separated": c.cells_separated, f"{m}.cells": c.cells})
    for m, base, cells in COMPARISONS:
        if base == "blind":
            c = paired_comparison(rows, m, base, cells)
            if c.n_pairs:
                out.update({f"{m}.blind_successes": c.baseline_successes, f"{m}.p_vs_blind": c.p_value})
    r = pooled([count_cell(rows, "random", c) for c in (*TABLE1, *TABLE2)])
    if r.n:
        out.update({"random.successes": r.k, "random.trials": r.n})
    for v, mt in sorted(metrics.items()):
        overall = mt.get("methods", {}).get("model", {}).get("overall", {})
        for name in ("ade_best", "ade_mean"):
            if name in overall:
                out[f"{v}.{name}"] = float(overall[name])
    return out
