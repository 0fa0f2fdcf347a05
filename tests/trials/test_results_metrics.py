"""Trials' stage metrics: k/n per cell, per table and in total, from the results rows."""

from palmcast.trials.results import TrialResult, cell_metrics


def test_cell_metrics_count_successes_and_trials_per_cell_table_and_total():
    def r(table, cell, i, ok):
        return TrialResult("goal", table, cell, i, "open_drawer", i, ok, "" if ok else "no_contact").row()

    rows = [r("table2", "open_drawer", 0, True), r("table2", "open_drawer", 1, False), r("table1", "drawer", 0, True)]
    m = cell_metrics(rows)
    assert m == {"table2.open_drawer.successes": 1, "table2.open_drawer.trials": 2, "table2.successes": 1,
                 "table2.trials": 2, "table1.drawer.successes": 1, "table1.drawer.trials": 1, "table1.successes": 1,
                 "table1.trials": 1, "successes": 2, "trials": 3}
