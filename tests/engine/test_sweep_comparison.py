"""The sweep comparison over training seeds, on a study-shaped headline (the report's metrics)."""

from __future__ import annotations

from types import SimpleNamespace

from palmcast.engine.sweep import comparison, markdown

AXES = [("train.train.seed", [0, 1, 2])]


def headline(uncond: int, goal: int, p: float) -> dict:
    """What the study's report logs: per method its paired successes (Table 1 for uncond, Table 2
    for goal), the random baseline's on the same trials, the McNemar p; the pooled random rate."""
    return {"report": {
        "uncond.successes": uncond, "uncond.trials": 100, "uncond.random_successes": 9, "uncond.p_vs_random": p,
        "goal.successes": goal, "goal.trials": 120, "goal.random_successes": 17, "goal.p_vs_random": p,
        "random.successes": 26, "random.trials": 220, "uncond.ade_best": 0.25,
    }}


def points(statuses=("ok", "ok", "ok")):
    plans = [SimpleNamespace(name=f"tiny-sweep+seed={s}", profile="tiny", overrides={"train.train.seed": s}) for s in (0, 1, 2)]
    heads = [headline(13, 19, 0.19), headline(21, 25, 0.02), headline(17, 22, 0.05)]
    records = [{"id": f"run{i}", "status": st, "headline": h} for i, (st, h) in enumerate(zip(statuses, heads, strict=True))]
    return plans, records


def test_each_method_gets_its_rate_per_seed_with_mean_and_min_max():
    c = comparison("tiny-sweep", AXES, *points())
    (g,) = c["groups"]
    assert g["params"] == {} and [r["train.train.seed"] for r in g["replicates"]] == [0, 1, 2]
    u = g["metrics"]["report: uncond (k/n)"]
    assert u["values"] == [[13, 100], [21, 100], [17, 100]]
    assert (u["mean"], u["min"], u["max"], u["n"]) == (17, 13, 21, 100)
    assert (u["rate_mean"], u["rate_min"], u["rate_max"]) == (0.17, 0.13, 0.21)
    md = markdown(c)
    assert "One seed is one draw" in md and "3 of 3 points ok" in md
    assert "| success rate (k/n) | seed=0 | seed=1 | seed=2 | mean | min–max |" in md
    assert "| report: uncond | 13/100 | 21/100 | 17/100 | 17/100 (17.0%) | 13/100–21/100 (13.0–21.0%) |" in md
    assert "| report: goal | 19/120 | 25/120 | 22/120 | 22/120 (18.3%) | 19/120–25/120 (15.8–20.8%) |" in md
    assert "| report: random | 26/220 | 26/220 | 26/220 | 26/220 (11.8%) | 26/220–26/220 (11.8–11.8%) |" in md
    assert "| report: uncond.p_vs_random | 0.19 | 0.02 | 0.05 | 0.08667 | 0.02–0.19 |" in md
    assert "| report: uncond.random_successes | 9 | 9 | 9 | 9 | 9–9 |" in md


def test_only_points_that_ended_ok_enter_the_figures():
    c = comparison("tiny-sweep", AXES, *points(("ok", "failed", "ok")))
    (g,) = c["groups"]
    assert g["metrics"]["report: uncond (k/n)"]["values"] == [[13, 100], [17, 100]]
    md = markdown(c)
    assert "2 of 3 points ok" in md and "| tiny-sweep+seed=1 | run1 | failed |" in md
    assert "| report: uncond | 13/100 | 17/100 | 15/100 (15.0%) |" in md


def test_a_rate_whose_n_differs_between_points_is_pooled():
    plans, records = points()
    records[1]["headline"]["report"]["uncond.trials"] = 50
    c = comparison("tiny-sweep", AXES, plans, records)
    u = c["groups"][0]["metrics"]["report: uncond (k/n)"]
    assert u["n"] is None and u["rate_mean"] == (13 + 21 + 17) / 250
    assert "| report: uncond | 13/100 | 21/50 | 17/100 | 51/250 pooled (20.4%) | 13.0–42.0% |" in markdown(c)
