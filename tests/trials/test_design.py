"""The trial plan: paired seeds, the paper's cells, the results table."""

import pytest

from palmcast.trials.design import (
    DEFAULT_METHOD_SUITES,
    METHODS,
    SUITES,
    TASK_OBJECT,
    TASKS,
    cell_by_key,
    plan,
)
from palmcast.trials.errors import TrialsError
from palmcast.trials.results import TrialResult, merge_csvs, read_csv, state, write_csv


def test_seeds_are_shared_across_methods():
    uncond = {(s.cell.key, s.index): s.seed for s in plan("uncond", 20, 10)}
    rnd = {(s.cell.key, s.index): s.seed for s in plan("random", 20, 10)}
    shared = set(uncond) & set(rnd)
    assert len(shared) == 100  # all of Table 1
    assert all(uncond[k] == rnd[k] for k in shared)
    # Different cells and indices get different seeds; the base seed changes them all.
    assert len(set(rnd.values())) == len(rnd)
    other = {(s.cell.key, s.index): s.seed for s in plan("random", 20, 10, base_seed=1)}
    assert all(other[k] != rnd[k] for k in rnd)


def test_plan_covers_the_papers_cells():
    goal = plan("goal", 20, 10)
    assert len(goal) == 6 * 20 + 3 * 10
    drawer = [s.task for s in goal if s.cell.key == "table2/open_drawer"]
    assert drawer.count("open_top_drawer") == drawer.count("open_bottom_drawer") == 10
    assert all(s.uses_goal for s in goal)
    assert not any(s.uses_goal for s in plan("uncond", 20, 10))
    assert {s.task for s in plan("oracle", 4, 1)} == set(TASKS)
    assert set(DEFAULT_METHOD_SUITES) == set(METHODS)
    assert TASK_OBJECT["move_veggies"] == "veggies" and TASK_OBJECT["close_bottom_drawer"] == "drawers"


def test_plan_errors_name_valid_values():
    with pytest.raises(TrialsError, match="valid methods: uncond"):
        plan("ours", 20, 10)
    with pytest.raises(TrialsError, match="valid suites"):
        plan("goal", 20, 10, suites=["table9"])
    with pytest.raises(TrialsError, match=">= 1"):
        plan("goal", 0, 10)
    with pytest.raises(TrialsError, match="valid cells"):
        cell_by_key("table1/sink")
    assert cell_by_key("table3/top_open") in SUITES["table3_goal"]


def _result(method, cell, index, success, mode="", **state_):
    c = cell_by_key(cell)
    return TrialResult(method, c.table, c.name, index, c.tasks[0], 7, success, mode,
                       (c.tasks[0],) if success else (), {"door": 0.0}, state_ or {"door": 0.123456})


def test_results_table_is_sorted_stable_and_validated(tmp_path):
    rs = [_result("uncond", "table1/door", 1, False, "stuck"), _result("uncond", "table1/door", 0, True, door=-0.00001)]
    write_csv(tmp_path / "a.csv", rs)
    write_csv(tmp_path / "b.csv", list(reversed(rs)))
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    rows = read_csv(tmp_path / "a.csv")
    assert [r["index"] for r in rows] == ["0", "1"]
    assert state(rows[0]) == {"door": 0.0} and state(rows[1]) == {"door": 0.1235}
    assert rows[1]["failure_mode"] == "stuck" and rows[0]["failure_mode"] == ""
    with pytest.raises(TrialsError, match="valid: no_contact, stuck, wrong_goal"):
        write_csv(tmp_path / "c.csv", [_result("uncond", "table1/door", 2, False, "tired")])


def test_merge_rejects_overlapping_shards(tmp_path):
    write_csv(tmp_path / "s0.csv", [_result("goal", "table2/open_door", 0, True)])
    write_csv(tmp_path / "s1.csv", [_result("goal", "table2/open_door", 1, False, "no_contact")])
    assert merge_csvs([tmp_path / "s0.csv", tmp_path / "s1.csv"], tmp_path / "m.csv") == 2
    with pytest.raises(TrialsError, match="two shards"):
        merge_csvs([tmp_path / "s0.csv", tmp_path / "s0.csv"], tmp_path / "m2.csv")


def test_read_csv_names_the_file(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("method,task\nx,y\n")
    with pytest.raises(TrialsError, match="bad.csv: header"):
        read_csv(p)


def test_config_suites_per_method():
    from palmcast.trials.runner import TrialsConfig

    cfg = TrialsConfig.from_params({"trials_per_cell": 2, "table3_trials": 1, "suites": {"oracle": ["table2"]}})
    assert {s.cell.table for s in cfg.specs("oracle")} == {"table2"}
    assert {s.cell.table for s in cfg.specs("random")} == {"table1", "table2"}  # default
    same = TrialsConfig.from_params({"suites": ["table1"]})
    assert {s.cell.table for s in same.specs("goal")} == {"table1"}
