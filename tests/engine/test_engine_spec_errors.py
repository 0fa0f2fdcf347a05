"""Malformed pipeline.yaml files and bad arguments: one clear line each, exit code 2."""

from __future__ import annotations

import textwrap

import pytest
from engine_helpers import cli, write

GOOD_STAGE = "def run(ctx):\n    ctx.outputs['out'].write_text('x')\n"

BASE = """
profiles:
  smoke:
    params: {a: {n: 1}, b: {n: 2}}
stages:
  a:
    params: a
    outputs: [out]
  b:
    params: b
    inputs: {x: a.out}
    outputs: [out]
"""

CASES = [
    # (name, pipeline.yaml text, extra CLI args, substrings expected in the one line)
    ("yaml-syntax", "profiles:\n  smoke: {params: {}\nstages: [", [], ["pipeline.yaml:", "YAML syntax error"]),
    ("empty", "", [], ["pipeline.yaml:1:", "empty"]),
    ("top-list", "- a\n- b\n", [], ["pipeline.yaml:1:", "expected a mapping"]),
    ("unknown-top-key", BASE.replace("stages:", "stagez:"), [], ["unknown key 'stagez'", "did you mean 'stages'"]),
    ("typo-stage-key", BASE.replace("    outputs: [out]\n  b:", "    ouputs: [out]\n  b:"), [], ["pipeline.yaml:8:", "stages.a.ouputs", "did you mean 'outputs'"]),
    ("no-outputs", BASE.replace("    outputs: [out]\n  b:", "    outputs: []\n  b:"), [], ["stages.a.outputs", "at least 1"]),
    ("dup-outputs", BASE.replace("    outputs: [out]\n  b:", "    outputs: [out, out]\n  b:"), [], ["stages.a.outputs", "duplicate output names"]),
    ("bad-stage-name", BASE.replace("  a:\n", "  Alpha:\n").replace("a.out", "Alpha.out"), [], ["stages.Alpha", "invalid name"]),
    ("params-type", BASE.replace("    params: a\n", "    params: 3\n"), [], ["pipeline.yaml:7:", "stages.a.params"]),
    ("shards-zero", BASE.replace("    params: a\n", "    params: a\n    shards: 0\n"), [], ["stages.a.shards"]),
    ("shards-unknown-param", BASE.replace("    params: a\n", "    params: a\n    shards: a.shardz\n"), [], ["stages.a.shards", "no parameter 'a.shardz'"]),
    ("shards-not-int", BASE.replace("    params: a\n", "    params: a\n    shards: a.n\n").replace("{n: 1}", "{n: x}"), [], ["stages.a.shards", "integer >= 1"]),
    ("unknown-stage-ref", BASE.replace("a.out", "aa.out"), [], ["pipeline.yaml:11:", "stages.b.inputs.x", "unknown stage 'aa'", "did you mean 'a'"]),
    ("unknown-output-ref", BASE.replace("a.out", "a.outt"), [], ["stages.b.inputs.x", "no output 'outt'", "did you mean 'out'"]),
    ("variant-needed", BASE.replace("    params: a\n", "    params: a\n    foreach: [p, q]\n"), [], ["stages.b.inputs.x", "has variants", "a[p].out"]),
    ("bad-ref-syntax", BASE.replace("a.out", "a:out"), [], ["stages.b.inputs.x", "expected STAGE.OUTPUT"]),
    ("cycle", BASE.replace("    params: a\n", "    params: a\n    inputs: {y: b.out}\n"), [], ["dependency cycle: ", "a -> b -> a"]),
    ("unknown-profile", BASE, ["--profile", "smok"], ["unknown profile 'smok'", "did you mean 'smoke'"]),
    ("extends-unknown", BASE.replace("  smoke:\n", "  smoke:\n    extends: base\n"), [], ["profiles.smoke.extends", "unknown profile 'base'"]),
    ("extends-cycle", BASE.replace("  smoke:\n", "  paper:\n    extends: smoke\n  smoke:\n    extends: paper\n"), [], ["profiles.paper.extends"]),
    ("bind-unknown-input", BASE.replace("    params: {a: {n: 1}, b: {n: 2}}\n", "    params: {a: {n: 1}, b: {n: 2}}\n    inputs: {b.z: a.out}\n"), [], ["profiles.smoke.inputs.b.z", "unknown input 'b.z'", "b.x"]),
    ("set-unknown", BASE, ["--set", "a.m=3"], ["--set a.m", "no parameter", "did you mean 'a.n'"]),
    ("set-malformed", BASE, ["--set", "a.n"], ["--set 'a.n'", "KEY=VALUE"]),
    ("set-list-on-scalar", BASE, ["--set", "a.n=[1, 2]"], ["--set a.n", "is a int", "not a list"]),
    ("set-mapping-value", BASE, ["--set", "a.n={x: 1}"], ["must be a scalar", "list of scalars"]),
    ("set-on-mapping", BASE, ["--set", "a=3"], ["--set a", "is a mapping", "--set a.n="]),
    ("dup-key", BASE.replace("    params: b\n", "    params: b\n    params: a\n"), [], ["pipeline.yaml:11:", "stages.b.params: duplicate key"]),
    ("foreach-empty", BASE.replace("    params: a\n", "    params: a\n    foreach: []\n"), [], ["stages.a.foreach", "at least one variant"]),
    ("missing-params", BASE.replace("    params: b\n", "    params: c\n"), [], ["stages.b.params", "no parameters 'c'"]),
    ("publish-two-outputs", BASE.replace("    outputs: [out]\n  b:", "    outputs: [out, more]\n    publish: reports/x\n  b:"), [], ["stages.a.publish", "2 outputs"]),
    ("publish-outside", BASE.replace("    outputs: [out]\n  b:", "    outputs: [out]\n    publish: ../x\n  b:"), [], ["stages.a.publish", "relative path"]),
    ("version", "version: 2\n" + BASE, [], ["pipeline.yaml:1:", "version"]),
    ("missing-input-path", BASE.replace("    params: a\n", "    params: a\n    inputs: {src: data/nope.txt}\n"), [], ["stage a: input 'src'", "data/nope.txt does not exist"]),
    ("unknown-stage-selected", BASE, ["bb"], ["unknown stage 'bb'", "did you mean 'b'"]),
]


def _project(tmp_path, text):
    (tmp_path / "pipeline.yaml").write_text(textwrap.dedent(text))
    write(tmp_path, "stages/a.py", GOOD_STAGE)
    write(tmp_path, "stages/b.py", GOOD_STAGE)
    return tmp_path


@pytest.mark.parametrize("name,text,args,expect", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("command", ["run", "status"])
def test_malformed(tmp_path, name, text, args, expect, command):
    root = _project(tmp_path, text)
    code, out, err = cli(root, command, *args)
    lines = err.strip().splitlines()
    assert code == 2, (out, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("palmcast: ")
    for e in expect:
        assert e in lines[0], lines[0]
    if name == "extends-cycle":
        assert "profile cycle: smoke -> paper -> smoke" in lines[0]


def test_cached_validation_reports_the_same(tmp_path):
    root = _project(tmp_path, BASE.replace("a.out", "aa.out"))
    first = cli(root, "status")
    second = cli(root, "status")  # the shape-validated spec now comes from .palmcast/spec/
    assert first[0] == second[0] == 2
    assert first[2] == second[2]


BAD_ARGS = [
    (["run", "-j", "0"], "-j must be >= 1"),
    (["run", "--frobnicate"], "unrecognized arguments: --frobnicate"),
    (["explode"], "invalid choice: 'explode'"),
    (["gc", "--keep-last", "0"], "--keep-last must be >= 1"),
    (["run", "-j", "two"], "invalid int value"),
    (["show"], "required: stage"),
]


@pytest.mark.parametrize("args,expect", BAD_ARGS)
def test_bad_arguments(tmp_path, args, expect):
    root = _project(tmp_path, BASE)
    code, out, err = cli(root, *args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0], err


def test_no_pipeline_file(tmp_path):
    code, out, err = cli(tmp_path, "status")
    assert code == 2 and "no pipeline.yaml here" in err and len(err.strip().splitlines()) == 1


def test_dynamic_import_must_be_declared(tmp_path):
    root = _project(tmp_path, BASE)
    write(root, "stages/a.py", "import importlib\n\ndef run(ctx):\n    importlib.import_module('js' + 'on')\n    ctx.outputs['out'].write_text('x')\n")
    code, out, err = cli(root, "status")
    assert code == 2 and "stages/a.py:4: import_module()" in err and "imports:" in err
    assert len(err.strip().splitlines()) == 1
    (root / "pipeline.yaml").write_text(textwrap.dedent(BASE).replace("    params: a\n", "    params: a\n    imports: [json]\n"))
    code, out, err = cli(root, "run")
    assert code == 0, err


def test_syntax_error_in_stage_module(tmp_path):
    root = _project(tmp_path, BASE)
    write(root, "stages/b.py", "def run(ctx)\n    pass\n")
    code, out, err = cli(root, "status")
    assert code == 2 and "stages/b.py:1: syntax error" in err


def test_param_only_edit_skips_schema_validation(tmp_path):
    import subprocess
    import sys

    from engine_helpers import REPO, env

    root = _project(tmp_path, BASE)
    assert cli(root, "status")[0] == 0
    (root / "pipeline.yaml").write_text(textwrap.dedent(BASE).replace("{n: 1}", "{n: 5, extra: [1, 2]}"))
    probe = ("import sys\nfrom palmcast.engine.cli import entry\nentry(['-C', sys.argv[1], 'show', 'a', '--json'])\n"
             "print('PYDANTIC', 'pydantic' in sys.modules)\n")
    p = subprocess.run([sys.executable, "-c", probe, str(root)], capture_output=True, text=True, env=env(), cwd=REPO)
    assert "PYDANTIC False" in p.stdout, p.stdout + p.stderr
    assert '"extra": [' in p.stdout and '"n": 5' in p.stdout
    # a structural edit is validated again (and still reported)
    (root / "pipeline.yaml").write_text(textwrap.dedent(BASE).replace("outputs: [out]\n  b:", "outputz: [out]\n  b:"))
    code, out, err = cli(root, "status")
    assert code == 2 and "unknown key 'outputz'" in err
    # a non-mapping params value is still caught by the schema
    (root / "pipeline.yaml").write_text(textwrap.dedent(BASE).replace("params: {a: {n: 1}, b: {n: 2}}", "params: [1, 2]"))
    code, out, err = cli(root, "status")
    assert code == 2 and "profiles.smoke.params" in err
