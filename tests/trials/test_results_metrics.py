"""Trials' stage metrics: k/n per cell, per table and in total, with each trial's outcome and a
digest of which scenes they were, from the results rows."""

from palmcast.trials.results import TrialResult, cell_metrics


def _row(table, cell, i, ok, seed=None, method="goal"):
    return TrialResult(method, table, cell, i, "open_drawer", i if seed is None else seed, ok,
                       "" if ok else "no_contact").row()


def test_cell_metrics_count_successes_and_trials_per_cell_table_and_total():
    rows = [_row("table2", "open_drawer", 0, True), _row("table2", "open_drawer", 1, False),
            _row("table1", "drawer", 0, True)]
    m = cell_metrics(rows)
    counts = {k: v for k, v in m.items() if k.endswith(("successes", "trials"))}
    assert counts == {"table2.open_drawer.successes": 1, "table2.open_drawer.trials": 2, "table2.successes": 1,
                      "table2.trials": 2, "table1.drawer.successes": 1, "table1.drawer.trials": 1,
                      "table1.successes": 1, "table1.trials": 1, "successes": 2, "trials": 3}
    # outcomes in table order: (table, cell, index)
    assert m["table2.open_drawer.outcomes"] == "10" and m["table1.outcomes"] == "1" and m["outcomes"] == "110"
    assert set(m) == set(counts) | {k[: -len("successes")] + s for k in counts if k.endswith("successes")
                                    for s in ("outcomes", "scenes")}


def test_scenes_digest_names_the_scenes_not_the_method_or_the_outcomes():
    a = cell_metrics([_row("table1", "drawer", 0, True, method="uncond"),
                      _row("table1", "drawer", 1, False, method="uncond")])
    b = cell_metrics([_row("table1", "drawer", 1, True, method="blind"),
                      _row("table1", "drawer", 0, False, method="blind")])
    assert a["scenes"] == b["scenes"] and a["outcomes"] == "10" and b["outcomes"] == "01"
    other_seed = cell_metrics([_row("table1", "drawer", 0, True, seed=7), _row("table1", "drawer", 1, False)])
    assert other_seed["scenes"] != a["scenes"]
