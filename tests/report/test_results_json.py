"""results.json: every cell of Tables 1-3 per method, recounted from the trials rows; forecast figures."""

import json

import pytest

from palmcast.report.results import FORECAST_KEYS, forecast_figures, results
from palmcast.trials.results import read_csv


def _rows(trials_dirs):
    return [r for m in sorted(trials_dirs) for r in read_csv(trials_dirs[m] / "trials.csv")]


def test_cells_recount_the_trials_tables(trials_dirs):
    rows = _rows(trials_dirs)
    cells = results(rows, {})["cells"]
    by_key = {(c["table"], c["method"], c["cell"]): c for c in cells}
    assert len(by_key) == len(cells)  # one entry per (table, method, cell)
    for (table, method, cell), c in by_key.items():
        sel = [r for r in rows if r["method"] == method and r["table"] == table
               and r["cell"] == (cell if ":" not in cell else "uncond")]
        if ":" in cell:  # Table 3 unconditioned: the configuration reached
            task = {"top_open": "open_top_drawer", "bottom_open": "open_bottom_drawer",
                    "bottom_close": "close_bottom_drawer"}[cell.split(":")[1]]
            assert c["k"] == sum(task in r["outcome"].split("+") for r in sel)
        else:
            assert c["k"] == sum(r["success"] == "1" for r in sel)
        assert c["n"] == len(sel) > 0
    # every table-1/2 row of every method is in some cell
    for table in ("table1", "table2"):
        for m in {r["method"] for r in rows if r["table"] == table}:
            n = sum(c["n"] for c in cells if c["table"] == table and c["method"] == m)
            assert n == sum(1 for r in rows if r["table"] == table and r["method"] == m)
    assert {c["table"] for c in cells} == {"table1", "table2", "table3"}


def test_forecast_figures_read_evaluate_metrics():
    m = {"robot_view": {"model": {"contact_error": 0.04, "rotation_error_deg": 25.0},
                        "constant": {"contact_error": 0.1}},
         "hand_free_start": {"hand_free": {"start_mean": 0.07}},
         "goal_ablation": {"validation": {"own_goal": {"ade_mean": 0.08}, "other_goal": {"ade_mean": 0.1}}}}
    got = forecast_figures(m)
    assert set(got) == set(FORECAST_KEYS)
    assert got["goal_gain_validation"] == pytest.approx(0.2)
    assert got["robot_contact_error"] == 0.04 and got["robot_contact_error_constant"] == 0.1
    assert forecast_figures({}) == dict.fromkeys(FORECAST_KEYS)  # not measured: null, never invented


def test_the_report_writes_results_json(trials_dirs, tmp_path):
    from palmcast.report.inputs import collect
    from palmcast.report.render import build
    from tests.report.test_report_stage import _inputs

    inp = collect(_inputs(trials_dirs, tmp_path), {}, {}, "smoke", 1)
    build(inp, tmp_path / "out")
    data = json.loads((tmp_path / "out" / "results.json").read_text())
    assert data["cells"] == results(inp.rows, inp.metrics)["cells"]
    assert set(data["forecast"]) == {"uncond"}
