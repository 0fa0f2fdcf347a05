"""Invalidation matrix: each case mutates the built base project and asserts
exactly which stages rerun (run record ``built``) and that each ran once."""

from __future__ import annotations

import os
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from engine_helpers import built, cli, counts, run, write, write_spec

GEN_DOWN = {"gen", "mid", "leaf", "fan[a]", "fan[b]", "shardy"}
MID_DOWN = {"mid", "leaf", "fan[a]", "fan[b]"}


def edit_spec(root: Path, fn: Callable[[dict], None]) -> None:
    spec = yaml.safe_load((root / "pipeline.yaml").read_text())
    fn(spec)
    write_spec(root, spec)


def set_param(root: Path, stage: str, key: str, value) -> None:
    edit_spec(root, lambda s: s["profiles"]["smoke"]["params"][stage].__setitem__(key, value))


def later(p: Path) -> None:
    """Make sure an edit gets a new mtime even on coarse-timestamp filesystems."""
    st = p.stat()
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))


def replace_in(p: Path, old: str, new: str) -> None:
    t = p.read_text()
    assert old in t
    p.write_text(t.replace(old, new))
    later(p)


def expect(root: Path, expected: set[str], *args: str) -> dict:
    before = counts(root)
    rec = run(root, *args)
    assert rec["_code"] == 0, rec["_err"]
    assert built(rec) == expected
    after = counts(root)
    ran = {k for k in after if after[k] != before.get(k, 0)}
    ran = {"shardy" if k.startswith("shardy#") else k for k in ran}
    assert ran == expected, f"executed {ran}, expected {expected}"
    return rec


# ------------------------------------------------------------------ params


def test_noop(proj):
    expect(proj, set())


def test_param_change_reruns_stage_and_dependants(proj):
    set_param(proj, "gen", "n", 3)
    expect(proj, GEN_DOWN)


def test_param_revert_is_a_cache_hit(proj):
    set_param(proj, "gen", "n", 3)
    expect(proj, GEN_DOWN)
    set_param(proj, "gen", "n", 2)
    expect(proj, set())


def test_leaf_param_change(proj):
    set_param(proj, "leaf", "k", 2)
    expect(proj, {"leaf"})


def test_independent_param_change(proj):
    set_param(proj, "side", "s", 5)
    expect(proj, {"side"})


def test_set_override_is_part_of_the_key(proj):
    expect(proj, {"leaf"}, "--set", "leaf.k=5")
    expect(proj, set(), "--set", "leaf.k=5")
    expect(proj, set())  # back to the file's value: still cached


def test_set_override_parses_yaml_scalars(proj):
    expect(proj, {"leaf"}, "--set", "leaf.k=2.5")
    code, out, _ = cli(proj, "show", "leaf", "--json", "--set", "leaf.k=2.5")
    assert '"k": 2.5' in out


def test_set_same_value_as_file_is_a_hit(proj):
    expect(proj, set(), "--set", "leaf.k=1")


def test_unrelated_new_param_does_not_invalidate(proj):
    edit_spec(proj, lambda s: s["profiles"]["smoke"]["params"].__setitem__("unused", {"z": 1}))
    expect(proj, set())


def test_new_key_inside_a_stage_subtree_invalidates(proj):
    set_param(proj, "mid", "extra", True)
    expect(proj, MID_DOWN)


def test_profile_switch_and_back(proj):
    expect(proj, {"leaf"}, "--profile", "other")
    expect(proj, set(), "--profile", "other")
    expect(proj, set())


def test_formatting_of_pipeline_yaml_does_not_invalidate(proj):
    p = proj / "pipeline.yaml"
    p.write_text("# comment at the top\n" + yaml.safe_dump(yaml.safe_load(p.read_text()), default_flow_style=True, sort_keys=True))
    expect(proj, set())


# ------------------------------------------------------------------ code


def test_helper_two_imports_deep(proj):
    replace_in(proj / "lib/deep.py", '"-deep1"', '"-deep2"')
    expect(proj, MID_DOWN)


def test_comment_only_edit_does_not_invalidate(proj):
    replace_in(proj / "lib/deep.py", "# a comment", "# another comment, longer")
    expect(proj, set())


def test_formatting_only_edit_does_not_invalidate(proj):
    replace_in(proj / "lib/deep.py", 'return "-deep1"', 'return (\n        "-deep1"\n    )')
    expect(proj, set())


def test_docstring_edit_does_not_invalidate(proj):
    replace_in(proj / "lib/deep.py", '"""Deep helper."""', '"""Deep helper, now documented at length."""')
    expect(proj, set())


def test_stage_module_edit(proj):
    replace_in(proj / "stages/leaf.py", "str(ctx.params[\"k\"])", "str(ctx.params[\"k\"]) + '!'")
    expect(proj, {"leaf"})


def test_unimported_module_edit_does_not_invalidate(proj):
    replace_in(proj / "lib/unused.py", "X = 1", "X = 2")
    expect(proj, set())


def test_new_import_of_project_module(proj):
    replace_in(proj / "stages/side.py", "from lib.count import count", "from lib.count import count\nimport lib.unused")
    expect(proj, {"side"})
    replace_in(proj / "lib/unused.py", "X = 1", "X = 3")
    expect(proj, {"side"})


def test_shared_helper_edit_reruns_every_importer(proj):
    replace_in(proj / "lib/count.py", 'f.write(name + "\\n")', 'f.write(name + "\\n")\n        f.flush()')
    expect(proj, {"gen", "mid", "leaf", "side", "fan[a]", "fan[b]", "shardy"})


def test_third_party_version_change(proj, tmp_path, monkeypatch):
    site = tmp_path / "site"
    write(site, "fakepkg/__init__.py", "VALUE = 1\n")
    info = site / "fakepkg-1.0.dist-info"
    write(site, "fakepkg-1.0.dist-info/METADATA", "Metadata-Version: 2.1\nName: fakepkg\nVersion: 1.0\n")
    write(site, "fakepkg-1.0.dist-info/top_level.txt", "fakepkg\n")
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", str(site) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    replace_in(proj / "stages/side.py", "from lib.count import count", "from lib.count import count\nimport fakepkg")
    expect(proj, {"side"})
    expect(proj, set())
    # "upgrade": the dist-info directory is renamed, which changes the site directory's mtime
    time.sleep(0.01)
    new = site / "fakepkg-1.1.dist-info"
    info.rename(new)
    (new / "METADATA").write_text("Metadata-Version: 2.1\nName: fakepkg\nVersion: 1.1\n")
    code, out, _ = cli(proj, "status")
    assert "stale       side  (package fakepkg 1.0 -> 1.1)" in out
    expect(proj, {"side"})
    sys.modules.pop("fakepkg", None)


# ------------------------------------------------------------------ inputs and deps


def test_external_input_content_change(proj):
    (proj / "data/in.txt").write_text("input-v2\n")
    expect(proj, GEN_DOWN)


def test_external_input_touch_only(proj):
    later(proj / "data/in.txt")
    expect(proj, set())


def test_external_input_rewritten_same_content_new_inode(proj):
    p = proj / "data/in.txt"
    t = p.read_text()
    p.unlink()
    p.write_text(t)
    expect(proj, set())


def test_external_input_same_size_edit(proj):
    (proj / "data/in.txt").write_text("input-v9\n")
    later(proj / "data/in.txt")
    expect(proj, GEN_DOWN)


def test_external_input_path_change_same_content(proj):
    shutil.copy(proj / "data/in.txt", proj / "data/in2.txt")
    edit_spec(proj, lambda s: s["stages"]["gen"]["inputs"].__setitem__("src", "data/in2.txt"))
    expect(proj, GEN_DOWN)


def test_input_rename(proj):
    edit_spec(proj, lambda s: s["stages"]["leaf"].__setitem__("inputs", {"y": "mid.out"}))
    expect(proj, {"leaf"})


def test_deps_file_change(proj):
    (proj / "data/template.txt").write_text("T2={}\n")
    expect(proj, GEN_DOWN)


def test_deps_file_touch_only(proj):
    later(proj / "data/template.txt")
    expect(proj, set())


def test_external_directory_input(proj):
    write(proj, "data/dir/a.txt", "a")
    write(proj, "data/dir/sub/b.txt", "b")
    edit_spec(proj, lambda s: s["stages"]["side"].__setitem__("inputs", {"d": "data/dir"}))
    expect(proj, {"side"})
    later(proj / "data/dir/sub/b.txt")
    expect(proj, set())
    write(proj, "data/dir/sub/c.txt", "c")
    expect(proj, {"side"})


# ------------------------------------------------------------------ structure


def test_stage_added(proj):
    write(proj, "stages/extra.py", "def run(ctx):\n    ctx.outputs['out'].write_text(ctx.inputs['x'].read_text())\n")
    edit_spec(proj, lambda s: s["stages"].__setitem__("extra", {"inputs": {"x": "gen.out"}, "outputs": ["out"]}))
    rec = run(proj)
    assert built(rec) == {"extra"}


def test_stage_removed(proj):
    edit_spec(proj, lambda s: s["stages"].pop("side"))
    rec = expect(proj, set())
    assert "side" not in rec["stages"]


def test_foreach_entry_added(proj):
    edit_spec(proj, lambda s: s["stages"]["fan"]["foreach"].__setitem__("c", {"f": 4}))
    expect(proj, {"fan[c]"})


def test_foreach_entry_params_changed(proj):
    edit_spec(proj, lambda s: s["stages"]["fan"]["foreach"].__setitem__("b", {"f": 9}))
    expect(proj, {"fan[b]"})


def test_shard_count_from_param(proj):
    set_param(proj, "shardy", "count", 3)
    rec = expect(proj, {"shardy"})
    assert len(rec["stages"]["shardy"]["units"]) == 4  # 3 shards + merge


def test_one_missing_shard_reruns_only_it_and_the_merge(proj):
    from palmcast.engine.store import rmtree

    rec = run(proj, "--dry-run")
    code, out, _ = cli(proj, "show", "shardy", "--json")
    import json

    key = json.loads(out)["shardy"]["key"]
    from palmcast.engine.keys import shard_key

    rmtree(proj / "artifacts" / key[:2] / key)
    s1 = shard_key(key, 1, 2)
    rmtree(proj / "artifacts" / s1[:2] / s1)
    before = counts(proj)
    rec = run(proj)
    assert built(rec) == {"shardy"}
    assert set(rec["stages"]["shardy"]["units"]) == {"shardy#shard-1-of-2", "shardy#merge"}
    after = counts(proj)
    assert {k for k in after if after[k] != before.get(k, 0)} == {"shardy#1", "shardy#merge"}


def test_deleted_artifact_rebuilds_only_that_stage(proj):
    code, out, _ = cli(proj, "show", "mid", "--path")
    from palmcast.engine.store import rmtree

    rmtree(Path(out.strip()))
    expect(proj, {"mid"})


def test_force(proj):
    expect(proj, {"leaf"}, "--force", "leaf")


def test_force_glob(proj):
    expect(proj, {"fan[a]", "fan[b]"}, "--force", "fan[*]")


def test_selection_glob_runs_upstream_only(proj):
    set_param(proj, "gen", "n", 5)
    rec = expect(proj, {"gen", "mid", "fan[a]", "fan[b]"}, "fan[*]")
    assert set(rec["stages"]) == {"gen", "mid", "fan[a]", "fan[b]"}


def test_until(proj):
    set_param(proj, "gen", "n", 5)
    rec = expect(proj, {"gen", "mid"}, "--until", "mid")
    assert set(rec["stages"]) == {"gen", "mid"}


def test_output_declared_but_not_written(proj):
    replace_in(proj / "stages/mid.py", 'ctx.outputs["out"].write_text', 'str')
    rec = run(proj)
    assert rec["_code"] == 1
    assert rec["stages"]["mid"]["action"] == "failed"
    assert "declared output(s) ['out'] were not written" in rec["stages"]["mid"]["error"]
    assert "palmcast: stage mid failed" in rec["_err"] and ".log" in rec["_err"]
    assert {n for n, s in rec["stages"].items() if s["action"] == "skipped"} == {"leaf", "fan[a]", "fan[b]"}
    assert not list((proj / "artifacts" / ".tmp").glob("*"))


def test_undeclared_output_fails(proj):
    replace_in(proj / "stages/side.py", 'ctx.outputs["out"].write_text(str(ctx.params["s"]))',
               'ctx.outputs["out"].write_text("x")\n    (ctx.outputs["out"].parent / "stray.txt").write_text("y")')
    rec = run(proj)
    assert rec["_code"] == 1
    assert "undeclared output(s) ['stray.txt']" in rec["stages"]["side"]["error"]


def test_failure_keep_going_builds_independent_work(proj):
    replace_in(proj / "stages/mid.py", "count(\"mid\")", "count(\"mid\")\n    raise RuntimeError('boom')")
    set_param(proj, "side", "s", 9)
    rec = run(proj, "--keep-going")
    assert rec["_code"] == 1
    assert rec["stages"]["mid"]["action"] == "failed"
    assert "RuntimeError: boom" in rec["stages"]["mid"]["error"]
    assert rec["stages"]["side"]["action"] == "built"
    assert "RuntimeError: boom" in rec["_err"]  # the log's last lines are shown


@pytest.mark.parametrize("variant", ["a", "b"])
def test_variant_params_merged(proj, variant):
    code, out, _ = cli(proj, "show", f"fan[{variant}]", "--json")
    import json

    assert json.loads(out)[f"fan[{variant}]"]["params"] == {"f": {"a": 2, "b": 3}[variant]}


def test_running_and_stale_lines_name_every_cause(proj):
    """A parameter and an input changed together: both causes on the `running` line, as --explain lists them."""
    set_param(proj, "gen", "n", 3)
    replace_in(proj / "data" / "in.txt", "input-v1", "input-v2")
    code, out, _ = cli(proj, "status", "gen")
    assert code == 0 and "stale       gen  (param gen.n changed: 2 -> 3; input 'src' content changed" in out
    code, out, err = cli(proj, "run", "gen")
    assert code == 0, err
    line = next(ln for ln in out.splitlines() if ln.startswith("running  gen"))
    assert "param gen.n changed: 2 -> 3" in line and "input 'src' content changed" in line
