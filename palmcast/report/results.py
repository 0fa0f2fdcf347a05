"""``results.json``: the report's figures for machines (comparisons across runs, CI checks, sweeps).

- ``cells``: one ``{"table", "method", "cell", "k", "n"}`` per cell of Tables 1–3 and per method
  that ran it (ablation methods too, under their own names); Table 3's unconditioned row has
  one cell per configuration reached (``top_open`` ...), counted as the report's Table 3 counts it.
- ``forecast``: per evaluated variant, what evaluate measured in the robot's view and on
  validation clips: ``robot_contact_error`` (and ``robot_contact_error_constant``),
  ``rotation_error_deg`` at contact, ``start_error_hand_free``, ``goal_gain_validation``
  (1 − own-goal mean ADE / another clip's, validation clips; goal variants only).
  A figure evaluate could not measure (no robot views bound, no smoke truth) is null.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from palmcast.report.tables import Row, count_cell, count_outcome
from palmcast.trials.design import TABLE1, TABLE2, TABLE3_CONFIGS, TABLE3_GOAL, TABLE3_UNCOND

FORECAST_KEYS = ("robot_contact_error", "robot_contact_error_constant", "rotation_error_deg",
                 "start_error_hand_free", "goal_gain_validation")


def cell_counts(rows: Sequence[Row]) -> list[dict[str, Any]]:
    """Every (table, method, cell) that has trials, with its successes k of n."""
    methods = sorted({r["method"] for r in rows})
    out = []
    for table, cells in (("table1", TABLE1), ("table2", TABLE2), ("table3", TABLE3_GOAL)):
        for m in methods:
            for c in cells:
                iv = count_cell(rows, m, c)
                if iv.n:
                    out.append({"table": table, "method": m, "cell": c.name, "k": iv.k, "n": iv.n})
    for m in methods:  # Table 3's unconditioned row: which configuration each trial reached
        for name, task in TABLE3_CONFIGS.items():
            iv = count_outcome(rows, m, TABLE3_UNCOND, task)
            if iv.n:
                out.append({"table": "table3", "method": m, "cell": f"uncond:{name}", "k": iv.k, "n": iv.n})
    return out


def _get(d: Mapping[str, Any] | None, *path: str) -> Any:
    for p in path:
        if not isinstance(d, Mapping) or p not in d:
            return None
        d = d[p]
    return d


def forecast_figures(metrics: Mapping[str, Any]) -> dict[str, float | None]:
    """One variant's figures from its evaluate metrics.json."""
    own = _get(metrics, "goal_ablation", "validation", "own_goal", "ade_mean")
    other = _get(metrics, "goal_ablation", "validation", "other_goal", "ade_mean")
    values = {
        "robot_contact_error": _get(metrics, "robot_view", "model", "contact_error"),
        "robot_contact_error_constant": _get(metrics, "robot_view", "constant", "contact_error"),
        "rotation_error_deg": _get(metrics, "robot_view", "model", "rotation_error_deg"),
        "start_error_hand_free": _get(metrics, "hand_free_start", "hand_free", "start_mean"),
        "goal_gain_validation": (1.0 - own / other) if own is not None and other else None,
    }
    return {k: (round(float(v), 6) if v is not None else None) for k, v in values.items()}


def results(rows: Sequence[Row], metrics: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    return {"cells": cell_counts(rows),
            "forecast": {v: forecast_figures(m) for v, m in sorted(metrics.items())}}


def write_results(path: Path, rows: Sequence[Row], metrics: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    data = results(rows, metrics)
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return data
