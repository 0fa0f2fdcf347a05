"""The report's headline figures as stage metrics equal a recount of the trials rows."""

from palmcast.report.headline import headline_metrics
from palmcast.report.tables import comparison_table, fmt_p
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


def test_headline_metrics_carry_the_blind_ablation(trials_dirs):
    """blind against random over both tables, and uncond/goal against blind, as in the comparisons table."""
    rows = [r for m in sorted(trials_dirs) for r in read_csv(trials_dirs[m] / "trials.csv")]
    h = headline_metrics(rows, {})
    both = {(c.table, c.name) for c in (*TABLE1, *TABLE2)}
    blind = [r for r in rows if r["method"] == "blind" and (r["table"], r["cell"]) in both]
    assert (h["blind.successes"], h["blind.trials"]) == (sum(r["success"] == "1" for r in blind), len(blind))
    assert h["blind.trials"] == 220
    table = {(row[0], row[1]): row for row in comparison_table(rows).rows}
    for m in ("uncond", "goal"):
        row = table[(m, "blind")]
        assert str(h[f"{m}.blind_successes"]) == row[4] and fmt_p(h[f"{m}.p_vs_blind"]) == row[5]
