"""Experiments: named runs, run records with metrics, ``runs``, ``diff``, ``--sweep`` and gc around them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml
from engine_helpers import built, cli, counts, run, write, write_spec

LEAF = """
from lib.count import count

def run(ctx):
    count("leaf")
    k = ctx.params["k"] + ctx.params["seed"]
    ctx.outputs["out"].write_text(ctx.inputs["x"].read_text() + str(k))
    ctx.log_metrics(**{"cell.successes": k, "cell.trials": 10, "score": 1.5 * k, "label": "x"})
"""


@pytest.fixture
def exp(proj: Path) -> Path:
    """The base project (tests/engine/conftest.py) with an empty store and a leaf that publishes
    into reports/{profile} and logs a success rate."""
    root = proj
    for d in ("artifacts", "runs", ".palmcast"):
        shutil.rmtree(root / d, ignore_errors=True)
    spec = yaml.safe_load((root / "pipeline.yaml").read_text())
    spec["profiles"]["smoke"]["params"]["leaf"] = {"k": 1, "seed": 0}
    spec["stages"]["leaf"].update(publish="reports/{profile}", types={"k": "int in [0, 10]", "seed": "int >= 0"})
    write_spec(root, spec)
    write(root, "stages/leaf.py", LEAF)
    return root


def latest(root: Path, label: str) -> dict:
    return json.loads((root / "artifacts" / "latest" / f"{label}.json").read_text())


def test_a_run_with_overrides_publishes_under_its_own_name(exp):
    assert run(exp)["_code"] == 0
    before = (latest(exp, "smoke"), (exp / "reports/smoke").read_text())
    rec = run(exp, "--set", "leaf.k=4")
    assert rec["_code"] == 0 and rec["name"] == "smoke+k=4" and rec["overrides"] == {"leaf.k": 4}
    assert (latest(exp, "smoke"), (exp / "reports/smoke").read_text()) == before  # the profile's own, untouched
    assert (exp / "reports/smoke+k=4").read_text().endswith("4") and before[1].endswith("1")
    assert latest(exp, "smoke+k=4")["leaf"]["key"] == rec["stages"]["leaf"]["key"] != before[0]["leaf"]["key"]
    assert (exp / "artifacts/latest/smoke+k=4/leaf").resolve() == (exp / "artifacts").resolve() / rec["stages"]["leaf"]["key"][:2] / rec["stages"]["leaf"]["key"]
    named = run(exp, "--name", "exp1", "--set", "leaf.k=5")
    assert named["name"] == "exp1" and (exp / "reports/exp1").read_text().endswith("5")
    assert latest(exp, "smoke") == before[0]


def test_bad_run_names_are_refused(exp):
    for name, why in (("smoke", "is a profile"), ("a/b", "use letters, digits")):
        code, _, err = cli(exp, "run", "-q", "--name", name)
        assert code == 2 and why in err and len(err.strip().splitlines()) == 1
    assert not counts(exp)


def test_records_carry_metrics_params_headline_and_platform(exp):
    first = run(exp)
    again = run(exp)
    assert built(again) == set()
    for rec in (first, again):  # built or reused: the record holds the metrics either way
        assert rec["stages"]["leaf"]["metrics"] == {"cell.successes": 1, "cell.trials": 10, "score": 1.5, "label": "x"}
        assert rec["headline"] == {"leaf": rec["stages"]["leaf"]["metrics"]}  # the only last stage with metrics
        assert rec["params"]["leaf"] == {"k": 1, "seed": 0}
        assert rec["platform"]["cpu"] and isinstance(rec["platform"]["isa"], list) and rec["platform"]["os"]
    manifest = json.loads((exp / "artifacts/latest/smoke/leaf/manifest.json").read_text())
    assert manifest["platform"]["cpu"] == first["platform"]["cpu"]


def test_runs_lists_newest_first_with_headline_metrics(exp):
    a = run(exp)
    b = run(exp, "--set", "leaf.k=3")
    code, out, _ = cli(exp, "runs")
    lines = out.splitlines()
    assert code == 0 and [ln.split()[0] for ln in lines] == [b["id"], a["id"]]
    assert "smoke+k=3" in lines[0] and "leaf.k=3" in lines[0] and "ok" in lines[0] and "leaf: cell 3/10" in lines[0]
    code, out, _ = cli(exp, "runs", "--json", "--name", "smoke+*")
    assert [r["id"] for r in json.loads(out)] == [b["id"]]


def test_diff_shows_exactly_the_changed_parameter_with_deltas_and_intervals(exp):
    a = run(exp)
    b = run(exp, "--set", "leaf.k=9")
    for left, right in ((a["id"], b["id"]), ("smoke", "smoke+k=9"), ("smoke", "leaf.k=9")):
        code, out, err = cli(exp, "diff", left, right, "--json")
        assert code == 0, err
        d = json.loads(out)
        assert d["params"] == [{"parameter": "leaf.k", "a": 1, "b": 9}]
        assert {m["metric"]: m["delta"] for m in d["metrics"]} == {"score": 12.0}  # label is equal; unchanged stages skipped
        (rate,) = d["rates"]
        assert (rate["stage"], rate["cell"], rate["a"], rate["b"], rate["overlap"]) == ("leaf", "cell", [1, 10], [9, 10], False)
        assert 0.0 < rate["a_interval"][0] < rate["a_interval"][1] < rate["b_interval"][0]
    code, out, _ = cli(exp, "diff", "smoke", "smoke+k=9")
    assert "| leaf.k | 1 | 9 |" in out and "| leaf | cell | 1/10 [0.02, 0.40] | 9/10 [0.60, 0.98] | NO | – |" in out
    code, _, err = cli(exp, "diff", "smoke", "nothing-like-this")
    assert code == 2 and "no run id, run name, profile" in err


PAIRED_LEAF = """
def run(ctx):
    k = ctx.params["k"]
    ctx.outputs["out"].write_text(str(k))
    outcomes = "1" * k + "0" * (10 - k) if ctx.params["seed"] == 0 else "0" * (10 - k) + "1" * k
    ctx.log_metrics(**{"cell.successes": k, "cell.trials": 10, "cell.outcomes": outcomes,
                       "cell.scenes": "s%d" % (ctx.params["seed"] // 2)})
"""


def test_diff_tests_two_runs_pair_by_pair_when_they_ran_the_same_scenes(exp):
    write(exp, "stages/leaf.py", PAIRED_LEAF)
    run(exp, "--set", "leaf.k=1")
    run(exp, "--set", "leaf.k=9")
    run(exp, "--set", "leaf.k=9", "--set", "leaf.seed=1")  # the same scenes (digest s0), other trials succeed
    run(exp, "--set", "leaf.k=9", "--set", "leaf.seed=2")  # other scenes (digest s1)
    cases = {"leaf.k=9": (0, 8, 2 / 2**8), "leaf.k=9,leaf.seed=1": (1, 9, 22 / 2**10)}
    for right, (a_only, b_only, p) in cases.items():
        code, out, err = cli(exp, "diff", "leaf.k=1", right, "--json")
        assert code == 0, err
        (rate,) = json.loads(out)["rates"]
        assert rate["paired"]["a_only"] == a_only and rate["paired"]["b_only"] == b_only
        assert rate["paired"]["p"] == pytest.approx(p)
        assert not json.loads(out)["metrics"]  # outcomes and scenes are shown through the rate, not as metrics
    code, out, _ = cli(exp, "diff", "leaf.k=1", "leaf.k=9,leaf.seed=2", "--json")
    assert json.loads(out)["rates"][0]["paired"] is None
    code, out, _ = cli(exp, "diff", "leaf.k=1", "leaf.k=9")
    assert "| leaf | cell | 1/10 [0.02, 0.40] | 9/10 [0.60, 0.98] | NO | 0 / 8, p = 0.0078 |" in out


def test_the_exact_mcnemar_p_matches_the_trials_library():
    from palmcast.engine.diff import mcnemar_two_sided
    from palmcast.trials.stats import mcnemar_exact

    for a_only, b_only in ((0, 0), (0, 8), (15, 6), (25, 6), (3, 3), (40, 12)):
        a = [True] * a_only + [False] * b_only + [True, False]
        b = [False] * a_only + [True] * b_only + [True, False]
        assert mcnemar_two_sided(a_only, b_only) == pytest.approx(mcnemar_exact(a, b).p_value, rel=1e-9)


def test_gc_after_a_named_run_keeps_what_either_plan_needs(exp):
    run(exp)
    run(exp, "--set", "leaf.k=2")
    write(exp, "data/in.txt", "input-v2\n")  # neither plan's latest is current any more: the store holds old keys only
    run(exp, "--name", "gone", "--set", "leaf.k=3")
    write(exp, "data/in.txt", "input-v1\n")
    code, out, _ = cli(exp, "gc")
    assert code == 0 and "removed 0 artifacts" in out
    for args in ((), ("--set", "leaf.k=2")):
        code, out, _ = cli(exp, "status", *args)
        assert "stale" not in out, out
    assert (exp / "artifacts/latest/gone").is_dir()  # the named run's links to its outputs
    code, out, _ = cli(exp, "gc", "--forget", "gone")
    assert "removed 0 artifacts" not in out and not (exp / "artifacts/latest/gone.json").exists()
    assert not (exp / "artifacts/latest/gone").exists()
    for args in ((), ("--set", "leaf.k=2")):
        assert "stale" not in cli(exp, "status", *args)[1]


def test_a_sweep_builds_shared_upstream_once_and_each_variant_once(exp):
    code, out, err = cli(exp, "run", "-q", "-j", "2", "--sweep", "mid.m=1,2")
    assert code == 0, err
    c = counts(exp)
    assert (c["gen"], c["side"], c["shardy#0"], c["shardy#merge"]) == (1, 1, 1, 1)  # upstream of mid: once
    assert (c["mid"], c["leaf"], c["fan[a]"], c["fan[b]"]) == (2, 2, 2, 2)  # downstream: once per value
    assert "comparison reports/smoke-sweep/sweep.md" in out
    for v in (1, 2):
        assert latest(exp, f"smoke-sweep+m={v}")["mid"]["key"]
    assert not (exp / "artifacts/latest/smoke.json").exists()  # the profile's own latest is untouched
    (exp / "counts.log").unlink()
    assert cli(exp, "run", "-q", "--sweep", "mid.m=1,2")[0] == 0 and not counts(exp)  # all cached
    code, out, _ = cli(exp, "diff", "smoke-sweep+m=1", "smoke-sweep+m=2", "--json")
    assert [p["parameter"] for p in json.loads(out)["params"]] == ["mid.m"]


def test_a_sweep_over_seeds_reports_mean_and_range(exp):
    code, out, err = cli(exp, "run", "-q", "--name", "s", "--sweep", "leaf.k=1,4", "--sweep", "leaf.seed=0,2", "--json")
    assert code == 0, err
    cmp = json.loads(out)
    assert cmp == json.loads((exp / "reports/s/sweep.json").read_text())
    assert cmp["replicates"] == ["leaf.seed"] and [p["name"] for p in cmp["points"]] == [
        "s+k=1+seed=0", "s+k=1+seed=2", "s+k=4+seed=0", "s+k=4+seed=2"]
    g1, g4 = cmp["groups"]
    assert g1["params"] == {"leaf.k": 1} and g4["params"] == {"leaf.k": 4}
    rate = g4["metrics"]["leaf: cell (k/n)"]
    assert rate["values"] == [[4, 10], [6, 10]] and (rate["mean"], rate["min"], rate["max"]) == (5, 4, 6)
    assert (rate["n"], rate["rate_mean"], rate["rate_min"], rate["rate_max"]) == (10, 0.5, 0.4, 0.6)
    md = (exp / "reports/s/sweep.md").read_text()
    assert "## leaf.k = 4" in md and "| leaf: cell | 4/10 | 6/10 | 5/10 (50.0%) | 4/10–6/10 (40.0–60.0%) |" in md and "One seed is one draw" in md


@pytest.mark.parametrize(("sweep", "message"), [
    ("leaf.k=1,abc", "palmcast: --sweep leaf.k: expected int in [0, 10], got 'abc' (str)"),
    ("leaf.k=1,11", "palmcast: --sweep leaf.k: expected int in [0, 10], got 11 (int)"),
    ("leaf.k", "palmcast: --sweep 'leaf.k': expected KEY=V1,V2,... e.g. --sweep train.train.seed=0,1,2"),
    ("leaf.kk=1,2", "palmcast: --sweep leaf.kk: profile 'smoke' has no parameter 'leaf.kk' (did you mean 'leaf.k' or"),
])
def test_every_bad_sweep_value_is_one_line_before_any_work(exp, sweep, message):
    code, out, err = cli(exp, "run", "-q", "--sweep", "mid.m=1,2", "--sweep", sweep)
    (line,) = err.strip().splitlines()
    assert code == 2 and line.startswith(message)
    assert not counts(exp) and not (exp / "runs").exists()


def test_derived_names_are_file_names():
    from palmcast.engine.runs import NAME_RE, derived_name

    assert derived_name("tiny", {"train.train.epochs": 2, "train.model.beta": 0.05}) == "tiny+beta=0.05+epochs=2"
    assert derived_name("tiny", {"a.seed": 1, "b.seed": 2}) == "tiny+a.seed=1+b.seed=2"  # same last component
    odd = derived_name("tiny", {"features.input_size": [256, 448], "x.name": "a b"})
    assert odd.startswith("tiny+set-") and NAME_RE.match(odd)
    assert odd == derived_name("tiny", {"x.name": "a b", "features.input_size": [256, 448]})  # order-free
