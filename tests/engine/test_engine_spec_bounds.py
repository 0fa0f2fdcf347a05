"""Issue 19: spec input that used to hang, escape the project or crash, and error text.

Each case is one line on stderr, exit 2, and bounded work (a pytest-timeout mark is the hang guard;
no test measures time).
"""

from __future__ import annotations

import textwrap

import pytest
from engine_helpers import cli, run, write

STAGE = "def run(ctx):\n    ctx.outputs['out'].write_text('x')\n"

BASE = """
profiles:
  smoke:
    params: {a: {n: 1, big: 1000000000, seed: 1}}
stages:
  a:
    params: a
    outputs: [out]
"""


def _project(tmp_path, text):
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "pipeline.yaml").write_text(textwrap.dedent(text))
    write(tmp_path, "stages/a.py", STAGE)
    return tmp_path


def _stage_key(extra: str) -> str:
    return BASE.replace("    outputs: [out]\n", "    outputs: [out]\n" + textwrap.indent(textwrap.dedent(extra), "    "))


BOMB = "".join(f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]\n" for i in range(1, 9))
CASES = [
    # item 2: publish may write only below the publish roots
    ("publish-into-store", _stage_key("publish: ./artifacts/ab/x/digest"), ["stages.a.publish", "outside the publish roots"]),
    ("publish-spec", _stage_key("publish: pipeline.yaml"), ["stages.a.publish", "outside the publish roots"]),
    ("publish-source", _stage_key("publish: stages/a.py"), ["stages.a.publish", "outside the publish roots"]),
    ("publish-git-hook", _stage_key("publish: ./.git/hooks/pre-commit"), ["stages.a.publish", "outside the publish roots"]),
    ("publish-dotdot-back", _stage_key("publish: reports/../stages/a.py"), ["stages.a.publish", "'..'"]),
    ("publish-the-root", _stage_key("publish: reports"), ["stages.a.publish", "outside the publish roots"]),
    ("publish-root-on-code", "publish_roots: [stages]\n" + _stage_key("publish: stages/x"), ["publish_roots.0", "may not be a publish root"]),
    ("publish-root-store", "publish_roots: [artifacts]\n" + _stage_key("publish: artifacts/x"), ["publish_roots.0", "may not be a publish root"]),
    # item 7: unbounded work
    ("shards-huge", _stage_key("shards: 100000000000000000000"), ["stages.a.shards", "less than or equal to 10000"]),
    ("shards-param-huge", _stage_key("shards: a.big"), ["stages.a.shards", "at most 10000", "1000000000"]),
    ("alias-bomb", "l0: &l0 [x]\n" + BOMB + textwrap.dedent(BASE), ["pipeline.yaml:2:", "YAML aliases"]),
    ("publish-format-spec", _stage_key('publish: "reports/{profile:>2000000000}"'), ["stages.a.publish", "no format specs"]),
    ("publish-attribute", _stage_key('publish: "reports/{profile.__class__.__name__}"'), ["stages.a.publish", "only {profile}"]),
    ("publish-stray-brace", _stage_key('publish: "reports/{profile"'), ["stages.a.publish", "only {profile}"]),
    # item 8: names become file names
    ("long-stage-name", BASE.replace("  a:\n", f"  {'a' * 300}:\n"), ["stages.aaaa", "at most 64 characters"]),
    ("long-variant-name", _stage_key(f"foreach: [{'v' * 300}]"), ["stages.a.foreach.0", "at most 64 characters"]),
    # item 9: error text
    ("python-tag-line", BASE + "x: !!python/object/apply:os.system [echo hi]\n", ["pipeline.yaml:9:", "python/object/apply"]),
    ("variant-slash", _stage_key('foreach: {"x/y": {}}'), ["stages.a.foreach.x/y", "invalid name 'x/y'"]),
    ("missing-input-line", _stage_key("inputs: {src: data/nope.txt}"), ["pipeline.yaml:9: stages.a.inputs.src:", "does not exist"]),
    ("empty-glob-line", _stage_key("inputs: {src: 'data/*.nope'}"), ["pipeline.yaml:9: stages.a.inputs.src:", "matches no file"]),
    ("missing-deps-line", _stage_key("deps: [x.txt, nope.txt]"), ["pipeline.yaml:9: stages.a.deps.1:", "'nope.txt' matches no file"]),
    # item 10: code and deps from outside the project
    ("entry-dotdot", _stage_key("entry: ../outside/evil.py"), ["stages.a.entry", "inside the project", "'..'"]),
    ("entry-absolute", _stage_key("entry: /tmp/evil.py"), ["stages.a.entry", "inside the project", "absolute"]),
    ("deps-dotdot", _stage_key("deps: [../outside/secret.txt]"), ["stages.a.deps.0", "'..'"]),
    ("input-dotdot", _stage_key("inputs: {x: data/../../secret}"), ["stages.a.inputs.x", "'..'"]),
]


@pytest.mark.timeout(60)  # a hang guard: these used to run for 20 s or without end
@pytest.mark.parametrize("name,text,expect", CASES, ids=[c[0] for c in CASES])
def test_refused_in_one_line_quickly(tmp_path, name, text, expect):
    root = _project(tmp_path, text)
    write(root, "x.txt", "x")
    for command in ("status", "run"):
        code, out, err = cli(root, command)
        lines = err.strip().splitlines()
        assert code == 2, (out, err)
        assert len(lines) == 1 and lines[0].startswith("palmcast: "), err
        for e in expect:
            assert e in lines[0], lines[0]
        assert "dict[" not in lines[0] and "constrained-str" not in lines[0]
    assert not (root / "artifacts").exists() or not any((root / "artifacts").rglob("out"))


def test_entry_symlinked_outside_the_project_is_refused(tmp_path):
    outside = tmp_path / "outside"
    write(outside, "evil.py", STAGE)
    root = tmp_path / "proj"
    _project(root, _stage_key("entry: stages/link.py"))
    (root / "stages" / "link.py").symlink_to(outside / "evil.py")
    code, out, err = cli(root, "run")
    assert code == 2 and "resolves outside the project" in err and len(err.strip().splitlines()) == 1


def test_absolute_deps_are_data_and_enter_the_key(tmp_path):
    data = tmp_path / "mounted.txt"
    data.write_text("one")
    root = _project(tmp_path / "proj", _stage_key(f"deps: [{data}]"))
    rec = run(root)
    assert rec["_code"] == 0, rec["_err"]
    data.write_text("two")
    code, out, err = cli(root, "status")
    assert code == 0 and f"deps file {data} changed" in out


def test_publish_below_a_declared_root(tmp_path):
    root = _project(tmp_path, "publish_roots: [site/out]\n" + _stage_key("publish: site/out/{profile}/a.txt"))
    rec = run(root)
    assert rec["_code"] == 0, rec["_err"]
    assert (root / "site/out/smoke/a.txt").read_text() == "x"


def test_set_float_over_int_names_the_change(tmp_path):
    root = _project(tmp_path, BASE)
    assert run(root)["_code"] == 0
    code, out, _ = cli(root, "status", "--set", "a.seed=1.0")
    assert "param a.seed changed: 1 -> 1.0" in out
    code, out, _ = cli(root, "status", "--set", "a.seed=true")
    assert "param a.seed changed: 1 -> true" in out


def test_publish_through_a_symlink_outside_the_project_is_refused_at_run_time(tmp_path):
    # the spec names reports/{profile}: a fine path; but reports/ is a symlink to a directory
    # outside the project, which only the run-time guard (after the build, before the copy) sees
    outside = tmp_path / "outside"
    outside.mkdir()
    root = _project(tmp_path / "proj", _stage_key("publish: reports/{profile}/a.txt"))
    (root / "reports").symlink_to(outside, target_is_directory=True)
    rec = run(root)
    assert rec["_code"] == 1 and rec["stages"]["a"]["action"] == "failed", rec["_err"]
    err = rec["stages"]["a"]["error"]  # publish refuses the link on the way (issue 34's check of every component)
    assert "not published to reports/smoke/a.txt" in err and "reports is a symlink" in err, err
    assert not list(outside.rglob("*"))  # nothing was written through the link
    (root / "reports").unlink()  # the link gone, the same artifact publishes inside the project
    rec = run(root)
    assert rec["_code"] == 0 and (root / "reports/smoke/a.txt").read_text() == "x", rec["_err"]
