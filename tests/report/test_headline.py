"""The report's headline figures as stage metrics equal a recount of the trials rows."""

from palmcast.report.headline import headline_metrics
from palmcast.report.tables import comparison_table
from palmcast.trials.design import TABLE1, TABLE2
from palmcast.trials.results import read_csv


def test_headline_metrics_are_the_paired_comparisons_and_ade(trials_dirs):
    rows = [r for m in sorted(trials_dirs) for r in read_csv(trials_dirs[m] / "trials.csv")]
    metrics = {"uncond": {"methods": {"model": {"overall": {"ade_best": 0.07, "ade_mean": 0.1}}}}}
    h = headline_metrics(rows, metrics)
    main = {(c.table, c.name) for c in TABLE1}
    mine = [r for r in rows if r["method"] == "uncond" and (r["table"], r["cell"]) in main]
    assert h["uncond.trials"] == len(mine) and h["uncond.successes"] == sum(r["success"] == "1" for r in mine)
    both = {(c.table, c.name) for c in (*TABLE1, *TABLE2)}
    rand = [r for r in rows if r["method"] == "random" and (r["table"], r["cell"]) in both]
    assert (h["random.successes"], h["random.trials"]) == (sum(r["success"] == "1" for r in rand), len(rand))
    assert (h["uncond.ade_best"], h["uncond.ade_mean"]) == (0.07, 0.1)
    table = {(row[0], row[1]): row for row in comparison_table(rows).rows}  # (method, baseline)
    vs_random = table[("goal", "random")]
    assert str(h["goal.successes"]) == vs_random[3] and str(h["goal.random_successes"]) == vs_random[4]
    assert f"{h['goal.cells_separated']}/{h['goal.cells']}" == vs_random[6]
