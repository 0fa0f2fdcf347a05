"""Issue 35: run names that identify their settings, and what ``diff``, ``runs``, ``status`` and ``gc``
say when a name, a side or an input is not what the user thinks (tests/engine/base_project.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml
from engine_helpers import cli, run, write, write_spec

LEAF = """
def run(ctx):
    k = ctx.params["k"] + ctx.params["seed"]
    ctx.outputs["out"].write_text(ctx.inputs["x"].read_text() + str(k))
    ctx.log_metrics(**{"cell.successes": k, "cell.trials": 10})
"""
SIDE = """
def run(ctx):
    ctx.outputs["out"].write_text(str(ctx.params["s"] + ctx.params["seed"]))
"""


@pytest.fixture
def exp(proj: Path) -> Path:
    """The base project with an empty store; two stages with a parameter called ``seed``."""
    root = proj
    for d in ("artifacts", "runs", ".palmcast"):
        shutil.rmtree(root / d, ignore_errors=True)
    spec = yaml.safe_load((root / "pipeline.yaml").read_text())
    spec["profiles"]["smoke"]["params"]["leaf"] = {"k": 1, "seed": 0}
    spec["profiles"]["smoke"]["params"]["side"] = {"s": 1, "seed": 0}
    spec["stages"]["leaf"].update(publish="reports/{profile}", types={"k": "int in [0, 10]", "seed": "int >= 0"})
    write_spec(root, spec)
    write(root, "stages/leaf.py", LEAF)
    write(root, "stages/side.py", SIDE)
    return root


def test_names_shorten_a_key_only_as_far_as_no_other_parameter_shares_it():
    from palmcast.engine.runs import derived_name

    leaves = {"train.train.seed", "train.train.epochs", "calibrate.seed", "trials.seed", "train.model.beta"}
    assert derived_name("tiny", {"train.train.epochs": 2}, leaves) == "tiny+epochs=2"
    assert derived_name("tiny", {"train.train.seed": 1}, leaves) == "tiny+train.seed=1"
    assert derived_name("tiny", {"calibrate.seed": 1}, leaves) == "tiny+calibrate.seed=1"
    names = {derived_name("tiny", ov, leaves) for ov in ({"train.train.seed": 1}, {"calibrate.seed": 1},
                                                           {"trials.seed": 1}, {"train.train.seed": "1"})}
    assert len(names) == 4  # the string "1" is quoted, so it takes the digest form
    assert derived_name("tiny", {"train.train.seed": "1"}, leaves).startswith("tiny+set-")


def test_two_runs_with_different_overrides_never_share_a_name_and_gc_keeps_both(exp):
    a = run(exp, "--set", "leaf.seed=1")
    b = run(exp, "--set", "side.seed=1")
    assert a["_code"] == b["_code"] == 0
    assert (a["name"], b["name"]) == ("smoke+leaf.seed=1", "smoke+side.seed=1")
    assert "published as 'smoke+side.seed=1'" in cli(exp, "run", "--set", "side.seed=1")[1]
    code, out, _ = cli(exp, "gc", "--dry-run")
    assert code == 0
    needed = {s["key"] for r in (a, b) for s in r["stages"].values()}
    assert not any(line.split()[-1] in needed for line in out.splitlines() if line.startswith("would remove "))


def test_an_explicit_name_is_not_reused_for_other_settings_until_forgotten(exp):
    assert run(exp, "--name", "exp1", "--set", "leaf.k=2")["_code"] == 0
    assert run(exp, "--name", "exp1", "--set", "leaf.k=2")["_code"] == 0  # the same settings: a rerun
    code, _, err = cli(exp, "run", "-q", "--name", "exp1", "--set", "leaf.k=3")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "--name exp1: already holds run" in err and "leaf.k=2" in err and "palmcast gc --forget 'exp1'" in err
    assert cli(exp, "gc", "--forget", "exp1")[0] == 0
    assert run(exp, "--name", "exp1", "--set", "leaf.k=3")["_code"] == 0


def test_a_sweep_beside_a_set_carries_the_set_in_its_point_names(exp):
    code, _, err = cli(exp, "run", "-q", "--sweep", "leaf.k=1,2", "--set", "side.s=3")
    assert code == 0, err
    names = {r["name"] for r in (json.loads(p.read_text()) for p in (exp / "runs").glob("*.json"))}
    assert names == {"smoke-sweep+s=3+k=1", "smoke-sweep+s=3+k=2"}
    code, _, err = cli(exp, "run", "-q", "--sweep", "leaf.kk=1,2")
    assert code == 2 and err.startswith("palmcast: --sweep leaf.kk: profile 'smoke' has no parameter"), err


def test_diff_and_runs_say_which_run_a_name_means(exp):
    first = run(exp, "--set", "leaf.k=4")
    second = run(exp, "--set", "leaf.k=4", "--force", "leaf")
    code, out, err = cli(exp, "diff", "smoke+k=4", first["id"], "--json")
    assert code == 0
    assert f"'smoke+k=4' names 2 runs; using the newest successful one, {second['id']}" in err
    assert json.loads(out)["a"].startswith(second["id"])
    code, out, _ = cli(exp, "runs")
    assert f"name smoke+k=4: 2 runs; `palmcast diff smoke+k=4 ...` means {second['id']}" in out


def test_diff_refuses_a_side_never_built_and_an_unknown_profile(exp):
    assert run(exp)["_code"] == 0
    code, out, err = cli(exp, "diff", "smoke", "other")
    assert code == 1 and not out and len(err.strip().splitlines()) == 1
    assert "B = other was never built: none of the 1 stages that differ from A" in err
    assert "`palmcast run --profile other`" in err
    code, out, err = cli(exp, "diff", "smoke", "leaf.k=5")
    assert code == 1 and "`palmcast run --profile smoke --set leaf.k=5`" in err
    code, out, err = cli(exp, "diff", "smoke", "smoke", "--profile", "nope")
    assert code == 2 and err.strip() == "palmcast: --profile nope: unknown profile 'nope' (valid: other, smoke)"
    code, _, err = cli(exp, "diff", "smoke", "latest")
    assert code == 2 and err.startswith("palmcast: diff: 'latest' is no run id") and "palmcast: palmcast" not in err


def test_a_key_value_side_is_set_against_the_other_sides_profile(exp):
    assert run(exp, "--profile", "other")["_code"] == 0
    assert run(exp, "--profile", "other", "--set", "leaf.k=2")["_code"] == 0
    code, out, err = cli(exp, "diff", "other", "leaf.k=2", "--json")
    assert code == 0, err
    assert json.loads(out)["params"] == [{"parameter": "leaf.k", "a": 7, "b": 2}]  # not smoke's 1


def test_status_shows_a_stage_waiting_for_a_missing_bound_input(exp):
    spec = yaml.safe_load((exp / "pipeline.yaml").read_text())
    spec["stages"]["gen"]["inputs"]["src"] = None
    spec["profiles"]["smoke"]["inputs"] = {"gen.src": "data/in.txt"}
    spec["profiles"]["other"]["inputs"] = {"gen.src": "data/not-yet"}
    write_spec(exp, spec)
    code, out, err = cli(exp, "status", "--profile", "other")
    assert code == 0, err
    lines = dict(line.split(None, 1)[::-1] for line in out.splitlines() if line.startswith("waiting"))
    assert lines["gen  (waiting for input 'src': data/not-yet does not exist yet (bound at pipeline.yaml:"
                 f"{_line(exp, 'gen.src: data/not-yet')}: profiles.other.inputs.gen.src))"] == "waiting"
    assert "leaf  (waiting for mid)" in lines and "side" not in " ".join(lines)
    code, _, err = cli(exp, "run", "-q", "--profile", "other")
    assert code == 2 and "profiles.other.inputs.gen.src: data/not-yet does not exist (input 'src' of stage gen" in err
    code, out, err = cli(exp, "status", "--profile", "other", "--set", "gen.src=data/in.txt")
    assert code == 0 and "waiting" not in out, err
    code, _, err = cli(exp, "status", "--set", "gen.src=stages/gen.py")
    assert code == 2 and "--set gen.src: input 'src' of stage gen takes a path under data/ or an absolute path" in err


def _line(root: Path, text: str) -> int:
    return next(i for i, ln in enumerate((root / "pipeline.yaml").read_text().splitlines(), 1) if text in ln.strip())


def test_error_lines_name_the_option_and_the_whole_command(exp):
    assert run(exp)["_code"] == 0
    code, _, err = cli(exp, "run", "-q", "--force", "lef")
    assert code == 2 and err.startswith("palmcast: --force lef: unknown stage 'lef'") and "'leaf'" in err
    code, out, _ = cli(exp, "runs", "--profile", "smok")
    assert code == 2 and not out
    code, out, _ = cli(exp, "runs", "--profile", "other")
    assert code == 0 and out.startswith("no run matches --profile other (1 runs recorded")
    code, _, err = cli(exp, "show", "leaf", "--path", "--profile", "other")
    assert code == 1 and "run `palmcast run leaf --profile other` first" in err
    code, _, err = cli(exp, "gc", "--forget", "nosuch")
    assert code == 2 and err.strip() == "palmcast: gc: --forget nosuch: no named run matches (there are no named runs)"
    code, _, err = cli(exp, "show", "lef")
    assert code == 2 and "(did you mean 'leaf'" in err


def test_diff_of_a_run_name_never_run_says_so(exp):
    assert run(exp)["_code"] == 0
    code, _, err = cli(exp, "diff", "smoke", "smoke+k=7")
    assert code == 2 and err.startswith("palmcast: diff: 'smoke+k=7' is no run id, run name, profile or KEY=VALUE"), err
