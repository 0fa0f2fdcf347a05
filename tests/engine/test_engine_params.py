"""Stage parameter types (``types:`` in pipeline.yaml): every value is checked before any stage runs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from engine_helpers import REPO, cli, counts, env, write_spec

TYPES = {
    "gen": {"n": "int >= 1"},
    "mid": {"m": "int in [0, 9]"},
    "leaf": {"k": "int >= 0", "mode": "one of fast, slow", "size": "list[int >= 1] len 2 | null"},
    "fan": {"f": "float > 0"},
}


@pytest.fixture
def typed_project(proj: Path):
    """The base project (tests/engine/conftest.py) with ``TYPES`` declared; ``mutate`` edits its spec."""
    def make(_tmp_path: Path, mutate=None) -> Path:
        return _typed(proj, mutate)
    return make


def _typed(root: Path, mutate=None) -> Path:
    spec = yaml.safe_load((root / "pipeline.yaml").read_text())
    for stage, types in TYPES.items():
        spec["stages"][stage]["types"] = types
    if mutate:
        mutate(spec)
    write_spec(root, spec)
    return root


def refused(root: Path, *args: str) -> str:
    """The one error line of a run that must stop before any work."""
    records = set((root / "runs").glob("*.json"))
    code, out, err = cli(root, "run", "-q", *args)
    assert code == 2, (code, out, err)
    assert not counts(root), "a stage ran before the parameters were checked"
    assert set((root / "runs").glob("*.json")) == records  # no run started
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize(("override", "message"), [
    ("gen.n=abc", "palmcast: --set gen.n: expected int >= 1, got 'abc' (str)"),
    ("gen.n=yes", "palmcast: --set gen.n: expected int >= 1, got true (bool)"),
    ("gen.n=0", "palmcast: --set gen.n: expected int >= 1, got 0 (int)"),
    ("gen.n=2.5", "palmcast: --set gen.n: expected int >= 1, got 2.5 (float)"),
    ("mid.m=10", "palmcast: --set mid.m: expected int in [0, 9], got 10 (int)"),
    ("gen.n=null", "palmcast: --set gen.n: expected int >= 1, got null (NoneType)"),
])
def test_every_bad_set_value_is_one_line_before_any_work(tmp_path, typed_project, override, message):
    root = typed_project(tmp_path)
    assert refused(root, "--set", override) == message


def test_a_float_takes_an_int_and_good_values_run(tmp_path, typed_project):
    root = typed_project(tmp_path)
    code, _, err = cli(root, "run", "-q", "--set", "fan.f=2", "--set", "gen.n=3")
    assert code == 0, err


def test_choices_lists_and_null(tmp_path, typed_project):
    def add(spec):
        spec["profiles"]["smoke"]["params"]["leaf"].update(mode="fast", size=None)

    root = typed_project(tmp_path, add)
    assert cli(root, "status", "--set", "leaf.mode=slow", "--set", "leaf.size=[2, 3]")[0] == 0
    assert refused(root, "--set", "leaf.mode=medium") == "palmcast: --set leaf.mode: expected one of fast, slow, got 'medium' (str)"
    assert refused(root, "--set", "leaf.size=[2]").startswith("palmcast: --set leaf.size: expected list[int >= 1] len 2 | null, got [2]")


def test_a_bad_profile_value_names_its_line_and_profile(tmp_path, typed_project):
    def bad(spec):
        spec["profiles"]["other"]["params"]["leaf"]["k"] = -3

    root = typed_project(tmp_path, bad)
    line = refused(root, "--profile", "other")
    assert line.startswith("palmcast: pipeline.yaml:") and line.endswith(": profiles.other.params.leaf.k: expected int >= 0, got -3 (int)")
    n = int(line.split(":")[2])
    assert "k: -3" in (root / "pipeline.yaml").read_text().splitlines()[n - 1]


def test_a_bad_variant_value_names_the_foreach_entry(tmp_path, typed_project):
    def bad(spec):
        spec["stages"]["fan"]["foreach"]["b"]["f"] = "three"

    root = typed_project(tmp_path, bad)
    assert refused(root).endswith(": stages.fan.foreach.b.f: expected float > 0, got 'three' (str)")


def test_an_undeclared_profile_parameter_is_a_typo(tmp_path, typed_project):
    def typo(spec):
        spec["profiles"]["other"]["params"]["gen"] = {"nn": 2}

    root = typed_project(tmp_path, typo)
    line = refused(root, "--profile", "other")
    assert line.endswith(": profiles.other.params.gen.nn: stage 'gen' declares no parameter 'nn' under types: (did you mean 'n'?)")


def test_a_bad_type_expression_is_a_spec_error(tmp_path, typed_project):
    def bad(spec):
        spec["stages"]["side"]["types"] = {"s": "integer"}

    root = typed_project(tmp_path, bad)
    line = refused(root)
    assert ": stages.side.types.s: unknown type 'integer'" in line


def test_a_checked_plan_is_remembered_so_status_imports_no_pydantic(tmp_path, typed_project):
    root = typed_project(tmp_path)
    assert cli(root, "status")[0] == 0
    probe = ("import sys\nfrom palmcast.engine.cli import entry\nentry(['-C', sys.argv[1], 'status'])\n"
             "print('PYDANTIC', 'pydantic' in sys.modules)\n")
    p = subprocess.run([sys.executable, "-c", probe, str(root)], capture_output=True, text=True, env=env(), cwd=REPO)
    assert "PYDANTIC False" in p.stdout, p.stdout + p.stderr


def test_the_study_refuses_the_issue_examples():
    # trials.record went with the recordings stage (a replay); an int that YAML reads as true is refused
    code, _, err = cli(REPO, "status", "--profile", "tiny", "--set", "trials.clips=yes")
    assert (code, err.strip()) == (2, "palmcast: --set trials.clips: expected int >= 0, got true (bool)")
    code, _, err = cli(REPO, "status", "--profile", "tiny", "--set", "trials.record=1")
    assert code == 2 and err.strip().startswith("palmcast: --set trials.record: profile 'tiny' has no parameter")
    code, _, err = cli(REPO, "status", "--profile", "tiny", "--set", "train.train.epochs=abc")
    assert (code, err.strip()) == (2, "palmcast: --set train.train.epochs: expected int >= 1, got 'abc' (str)")
