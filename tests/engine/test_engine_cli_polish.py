"""The command line's papercuts, one test each: upward search, --profile everywhere, one error
prefix, CLI typos blamed on the CLI, help on every option, dag marks, ranked suggestions."""

from __future__ import annotations

import argparse
import contextlib
import io
import os

import pytest
from engine_helpers import cli, run, write, write_spec

from palmcast.engine.cli import build_parser, entry
from palmcast.engine.spec import edit_distance, suggest

STAGE = """
def run(ctx):
    ctx.outputs["out"].write_text(str(ctx.params["n"]))
"""


def make(root):
    write_spec(root, {
        "default_profile": "smoke",
        "profiles": {"smoke": {"params": {"a": {"n": 1}, "b": {"n": 2}}}, "tiny": {"extends": "smoke"}},
        "stages": {
            "train": {"entry": "stages/s.py", "params": "a", "outputs": ["out"]},
            "trials": {"entry": "stages/s.py", "params": "b", "inputs": {"x": "train.out"}, "outputs": ["out"], "foreach": ["uncond", "goal"]},
        },
    })
    write(root, "stages/s.py", STAGE)
    return root


def _entry_in(cwd, *args):
    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = entry(list(args))
    finally:
        os.chdir(old)
    return code, out.getvalue(), err.getvalue()


def test_pipeline_yaml_is_found_in_a_directory_above(tmp_path):
    root = make(tmp_path)
    (root / "docs" / "deep").mkdir(parents=True)
    code, out, err = _entry_in(root / "docs" / "deep", "status")
    assert code == 0, err
    assert "stale       train" in out
    code, out, err = cli(root / "docs", "dag")  # -C DIR searches upward from DIR too
    assert code == 0 and "train" in out, err


def test_profile_on_every_subcommand():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sp in sub.choices.items():
        if name == "remote":  # add/list/remove a remote of this clone: no plan, so no profile
            continue
        flags = {f for a in sp._actions for f in a.option_strings}
        assert "--profile" in flags, name


def test_gc_profile_keeps_only_that_profiles_artifacts(tmp_path):
    root = make(tmp_path)
    assert run(root)["_code"] == 0
    assert run(root, "--profile", "tiny", "--set", "a.n=5")["_code"] == 0
    code, out, err = cli(root, "gc", "--profile", "smok")
    assert code == 2 and err.startswith("palmcast: --profile smok:") and "did you mean 'smoke'" in err
    code, out, err = cli(root, "gc", "-n", "--profile", "smoke")
    assert code == 0, err
    assert "would remove 3 artifacts" in out  # tiny's train (a.n=5) and the two trials that read it
    code, out, err = cli(root, "gc", "-n")
    assert "would remove 0 artifacts" in out


def test_one_prefix_per_error(tmp_path):
    root = make(tmp_path)
    for args in (["run", "-j", "0"], ["gc", "--keep-last", "0"], ["run", "--no-such-flag"]):
        code, out, err = cli(root, *args)
        assert code == 2, args
        line = err.strip()
        assert len(line.splitlines()) == 1 and line.startswith("palmcast: ") and "palmcast: palmcast" not in line, line
        assert line.count("palmcast ") <= 1, line  # only the "see palmcast run --help" hint


def test_cli_profile_typo_is_blamed_on_the_cli(tmp_path):
    root = make(tmp_path)
    for command in ("run", "status", "dag", "show train", "verify"):
        code, out, err = cli(root, *command.split(), "--profile", "smok")
        assert code == 2, command
        assert err.startswith("palmcast: --profile smok: unknown profile 'smok' (did you mean 'smoke'?)"), err
        assert "pipeline.yaml:" not in err, err


def test_every_option_has_help():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for sp in [parser, *sub.choices.values()]:
        for a in sp._actions:
            if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            assert a.help, f"{sp.prog}: {a.option_strings or a.dest} has no help text"


def test_dag_marks_stale_and_up_to_date(tmp_path):
    root = make(tmp_path)
    assert run(root, "train")["_code"] == 0
    code, out, err = cli(root, "dag")
    assert code == 0, err
    lines = dict(line.split("  ", 1) for line in out.splitlines())
    assert lines["train"] == "(up to date)"
    assert "(stale: never built in profile 'smoke')" in lines["trials[goal]"]
    code, out, _ = cli(root, "dag", "--mermaid")
    assert "classDef fresh" in out and "classDef stale" in out
    assert "  class s0 fresh" in out and "  class s1,s2 stale" in out


def test_dag_without_marks_when_keys_cannot_be_computed(tmp_path):
    root = make(tmp_path)
    spec = (root / "pipeline.yaml").read_text().replace("params: a\n", "params: a\n    inputs: {src: data/missing.txt}\n", 1)
    (root / "pipeline.yaml").write_text(spec)
    code, out, err = cli(root, "dag")
    assert code == 0 and "train  <- data/missing.txt" in out and "stale" not in out
    assert err.startswith("palmcast: dag: stages not marked") and len(err.strip().splitlines()) == 1


def test_suggestions_are_ranked_by_edit_distance(tmp_path):
    assert edit_distance("trian", "train") == 1 and edit_distance("kitten", "sitting") == 3
    assert suggest("trian", {"trials[uncond]", "train", "trials[goal]"}).startswith(" (did you mean 'train'")
    root = make(tmp_path)
    code, out, err = cli(root, "show", "trian")
    assert code == 2 and "did you mean 'train'" in err, err
    assert "trials" not in err.split("'train'")[0], err  # train comes first


@pytest.mark.parametrize("word,best", [("smok", "smoke"), ("tarin", "train"), ("trials[gaol]", "trials[goal]")])
def test_nearest_suggestion_first(word, best):
    opts = {"smoke", "train", "trials[goal]", "trials[uncond]", "tiny", "trials"}
    assert suggest(word, opts).startswith(f" (did you mean '{best}'")
