"""Issue 34: inputs that hung or raised a traceback are one line (or one warning and a rebuilt
cache), never a hang: damaged binary and JSON engine files, huge or deep ``--set`` values and
``types:``, an unbounded sweep grid, globs that walk the whole file system.

Hang guards are pytest-timeout limits, not assertions on time. Each test failed on the main
of the issue's date (checked against its code)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from engine_helpers import cli, run
from mini_project import SPEC, write_mini

pytestmark = pytest.mark.timeout(120)

NESTED = "[" * 100_000


@pytest.fixture(scope="module")
def mini_built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = write_mini(tmp_path_factory.mktemp("mini") / "proj")
    assert run(root)["_code"] == 0
    import time

    time.sleep(0.15)  # past the racy window: the closure and checked caches keep only settled signatures
    assert cli(root, "status")[0] == 0  # every cache written
    return root


@pytest.fixture
def mini(mini_built: Path, tmp_path: Path) -> Path:
    import shutil

    root = tmp_path / "proj"
    shutil.copytree(mini_built, root, symlinks=True)
    return root


def _quiet(err: str) -> bool:
    """Nothing on stderr but ``palmcast: warning:`` lines."""
    return "Traceback" not in err and all(x.startswith("palmcast: warning: ") for x in err.splitlines())


@pytest.mark.timeout(60)
def test_a_damaged_checked_cache_is_one_warning_not_a_hang(mini):
    from palmcast.engine import jsonio

    for args in (["status"], ["run", "-q"]):
        (mini / ".palmcast/checked.bin").write_bytes(b"[" * 100)  # on main: status and run hung
        jsonio._warned.clear()  # one warning per file and process: these commands share the process
        code, out, err = cli(mini, *args)
        assert code == 0 and _quiet(err) and "checked.bin" in err, (args, err)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("which", ["stamp", "tree"])
def test_other_marshal_caches_damaged_the_same_way_are_discarded(mini, which, tmp_path):
    from engine_helpers import cli_proc

    if which == "tree":  # a directory input, so a tree cache exists
        (mini / "pipeline.yaml").write_text(SPEC.replace("inputs: {d: make.d}", "inputs: {d: make.d, all: data}"))
        assert cli(mini, "run", "-q")[0] == 0
        files = list((mini / ".palmcast/trees").iterdir())
    else:
        import time

        cli_proc(mini, "status", extra_env={"PALMCAST_FASTPATH": "0"})  # caches settled first
        time.sleep(0.15)  # past the racy window: only then is a stamp kept
        assert cli_proc(mini, "status").returncode == 0  # the full command leaves a stamp
        files = list((mini / ".palmcast/fast").iterdir())
    assert files
    for f in files:
        f.write_bytes(b"[" * 100)
    p = cli_proc(mini, "status", timeout=50)
    assert p.returncode == 0 and _quiet(p.stderr), p.stderr


JSON_FILES = ["codecache.json", "closures.json", "statcache.json", "spec", "latest", "runs", "manifest"]


@pytest.mark.parametrize("what", JSON_FILES)
def test_deeply_nested_json_in_any_engine_file_is_never_a_traceback(mini, what):
    from palmcast.engine.store import Store

    if what == "spec":
        targets = list((mini / ".palmcast/spec").glob("*.json"))
    elif what == "latest":
        targets = [mini / "artifacts/latest/smoke.json"]
    elif what == "runs":
        targets = list((mini / "runs").glob("*.json"))
    elif what == "manifest":
        p = Store(mini).path(Store(mini).latest("smoke")["use"]["key"]) / "manifest.json"
        p.chmod(0o644)
        targets = [p]
    else:
        targets = [mini / ".palmcast" / what]
    assert targets and all(t.exists() for t in targets)
    for t in targets:
        t.write_text(NESTED)
    if what == "manifest":
        assert "artifact damaged" in cli(mini, "status", "--explain")[1]
    for args in (["status"], ["run", "-q"], ["gc", "--dry-run"], ["runs"], ["verify"], ["show", "use"]):
        code, out, err = cli(mini, *args)
        assert "Traceback" not in err and "RecursionError" not in err, (args, err)  # on main: RecursionError
        assert code == 0 and _quiet(err), (args, err)  # a damaged manifest: `run` rebuilt the artifact
    code, out, err = cli(mini, "runs", "--json")
    rid = json.loads(out)[0]["id"] if code == 0 and json.loads(out) else None
    if rid:
        code, out, err = cli(mini, "diff", rid, "smoke")
        assert "Traceback" not in err and "RecursionError" not in err, err


def _one(tmp_path: Path, types: str = "n: int", params: str = "{n: 1}") -> Path:
    root = tmp_path / "one"
    (root / "stages").mkdir(parents=True)
    typed = "".join(f"      {t.strip()}\n" for t in types.split("\n"))
    (root / "pipeline.yaml").write_text(f"profiles:\n  smoke:\n    params: {{a: {params}}}\nstages:\n  a:\n"
                                        f"    params: a\n    outputs: [out]\n    types:\n{typed}")
    (root / "stages/a.py").write_text("def run(ctx):\n    ctx.outputs['out'].write_text('x')\n")
    return root


SETS = [
    ("huge-int", "a.n=" + "9" * 5000, "a number of 5000 digits"),  # on main: ValueError (integer string conversion)
    ("deep", "a.n=" + "[" * 5000, "nests brackets"),  # on main: RecursionError
    ("long", "a.n=" + "x" * 20_000, "characters long"),
]


@pytest.mark.parametrize("arg,want", [(a, w) for _, a, w in SETS], ids=[i for i, _, _ in SETS])
def test_set_values_are_bounded(tmp_path, arg, want):
    root = _one(tmp_path)
    for cmd in ("status", "run"):
        code, out, err = cli(root, cmd, "--set", arg)
        assert code == 2 and len(err.strip().splitlines()) == 1 and "--set a.n" in err and want in err, err


TYPES = [
    ("bound-digits", "n: int >= " + "9" * 5000, "stages.a.types.n"),  # on main: pydantic SchemaError traceback
    ("bound-40-digits", "n: int >= " + "9" * 40, "bad bound"),
    ("bound-float-for-int", "n: int >= 1.5", "expected a finite integer"),
    ("nested-lists", "n: " + "list[" * 500 + "int" + "]" * 500, "stages.a.types.n"),  # on main: RecursionError
    ("nested-lists-short", "n: " + "list[" * 20 + "int" + "]" * 20, "nested more than"),
]


@pytest.mark.parametrize("types,want", [(t, w) for _, t, w in TYPES], ids=[i for i, _, _ in TYPES])
def test_type_expressions_are_bounded(tmp_path, types, want):
    code, out, err = cli(_one(tmp_path, types), "status")
    assert code == 2 and len(err.strip().splitlines()) == 1 and want in err and "Traceback" not in err, err


def test_a_huge_integer_in_pipeline_yaml_is_one_line_with_its_line(tmp_path):
    code, out, err = cli(_one(tmp_path, params="{n: " + "9" * 5000 + "}"), "status")
    assert code == 2 and "pipeline.yaml:3:" in err and "5000 digits" in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.timeout(60)
def test_the_sweep_grid_is_bounded(tmp_path):
    root = _one(tmp_path, "n: int\n      m: int\n      o: int", "{n: 1, m: 1, o: 1}")
    axes = [f"a.{k}=" + ",".join(str(i) for i in range(100)) for k in "nmo"]
    code, out, err = cli(root, "run", "--dry-run", *(x for a in axes for x in ("--sweep", a)))  # on main: a million plans
    assert code == 2 and "1000000 grid points" in err and "at most 10000" in err and len(err.strip().splitlines()) == 1


@pytest.mark.timeout(60)
@pytest.mark.parametrize("where", ["inputs", "deps"])
def test_a_glob_from_the_filesystem_root_is_refused(tmp_path, where):
    root = _one(tmp_path)
    spec = (root / "pipeline.yaml").read_text()
    extra = "    inputs: {src: '/**/in.txt'}\n" if where == "inputs" else "    deps: ['/**/in.txt']\n"
    (root / "pipeline.yaml").write_text(spec.replace("    outputs: [out]\n", "    outputs: [out]\n" + extra))
    code, out, err = cli(root, "status")  # on main: walked the whole file system
    assert code == 2 and "the glob would walk /" in err and len(err.strip().splitlines()) == 1, err


def test_a_glob_below_a_named_directory_outside_the_project_still_works(tmp_path):
    data = tmp_path / "mounted"
    (data / "x").mkdir(parents=True)
    (data / "x" / "a.txt").write_text("a")
    root = _one(tmp_path)
    spec = (root / "pipeline.yaml").read_text()
    (root / "pipeline.yaml").write_text(spec.replace("    outputs: [out]\n", f"    outputs: [out]\n    inputs: {{src: '{data}/**/*.txt'}}\n"))
    code, out, err = cli(root, "status")
    assert code == 0, err
