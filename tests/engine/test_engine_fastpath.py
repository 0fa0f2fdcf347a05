"""The front door (palmcast/engine/fastpath.py): status and a no-op run answered from a stamp,
and never once anything the full engine could see has changed."""

from __future__ import annotations

import compileall
import json
import os
import re
import shutil
import time
from pathlib import Path

import pytest
from base_project import base_spec
from engine_helpers import REPO, cli_proc, write, write_spec

WHY = {"PALMCAST_FASTPATH": "why"}
ANSWERED = "palmcast: fast path: answered from the stamp"


def settle() -> None:
    time.sleep(0.15)  # past the racy window (hashing.RACY_NS): only then is a stamp kept


def status(root: Path, *args: str, extra: dict[str, str] | None = None) -> tuple[str, str]:
    p = cli_proc(root, "status", *args, extra_env={**WHY, **(extra or {})})
    assert p.returncode == 0, p.stderr
    return p.stdout, p.stderr


def stamped(root: Path, *args: str, cmd: str = "status", extra: dict[str, str] | None = None, **kw: object) -> str:
    """Run ``cmd`` until a stamp answers it; the stamp's stdout. The engine's caches are warmed
    first, so the stamp is made by a command that looked at no more than a warm one does."""
    for _ in range(2):
        cli_proc(root, cmd, *args, extra_env={**(extra or {}), "PALMCAST_FASTPATH": "0"}, **kw)
        settle()
    for _ in range(3):
        p = cli_proc(root, cmd, *args, extra_env={**WHY, **(extra or {})}, **kw)
        assert p.returncode == 0, p.stderr
        if ANSWERED in p.stderr:
            return p.stdout
        settle()
    raise AssertionError(f"no stamp answered {cmd}: {p.stderr}")


def full(root: Path, *args: str, cmd: str = "status") -> str:
    p = cli_proc(root, cmd, *args, extra_env={"PALMCAST_FASTPATH": "0"})
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_status_is_answered_from_its_stamp_with_the_engines_text(proj: Path) -> None:
    text = stamped(proj)
    assert text == full(proj) and "up to date  leaf" in text
    out, err = status(proj)
    assert ANSWERED in err and out == text
    assert stamped(proj, "--json") == full(proj, "--json")


def test_without_the_fast_path_no_stamp_is_written_or_read(proj: Path) -> None:
    settle()
    for _ in range(3):
        full(proj)
    assert not (proj / ".palmcast" / "fast").exists()


def _normal(text: str) -> str:
    text = re.sub(r"\d{8}T\d{12}Z-\d+", "ID", text)
    text = re.sub(r"\d\d:\d\d:\d\d", "HMS", text)
    return re.sub(r"in \d+\.\d\d s", "in D s", text)


def test_a_replayed_noop_run_writes_the_record_and_lines_the_engine_would(proj: Path) -> None:
    settle()
    engine = full(proj, cmd="run")
    replayed = stamped(proj, cmd="run")
    assert _normal(replayed) == _normal(engine) and "ok: 0 built" in replayed
    records = sorted((proj / "runs").glob("*.json"))
    a, b = (json.loads(p.read_text()) for p in records[-2:])  # the engine's (stamp kept) and the stamp's
    volatile = ("id", "started", "ended", "duration_s")
    assert {k: v for k, v in a.items() if k not in volatile} == {k: v for k, v in b.items() if k not in volatile}
    assert b["id"] in replayed and b["id"] != a["id"] and records[-1].name == f"{b['id']}.json"


def _mtime_kept(p: Path, new: str) -> None:
    st = p.stat()
    p.write_text(new)
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))


def _edit_param(root: Path) -> None:
    spec = base_spec()
    spec["profiles"]["smoke"]["params"]["leaf"]["k"] = 5
    write_spec(root, spec)


CHANGES = {
    "a parameter": (_edit_param, "leaf"),
    "an input edited in place, its mtime restored": (lambda r: _mtime_kept(r / "data" / "in.txt", "input-v2\n"), "gen"),
    "a deps file edited, its mtime restored": (lambda r: _mtime_kept(r / "data" / "template.txt", "U={}\n"), "gen"),
    "a stage's code edited, its mtime restored": (
        lambda r: _mtime_kept(r / "stages" / "leaf.py", (r / "stages" / "leaf.py").read_text() + "\nX = 2\n"), "leaf"),
    "a helper two imports deep": (lambda r: _mtime_kept(r / "lib" / "deep.py", "def suffix():\n    return '-deep2'\n"), "mid"),
    "an artifact's output rewritten": (None, "leaf"),
    "an artifact's output rewritten, its mtime restored": (None, "leaf"),
    "an artifact removed (as gc does)": (None, "leaf"),
}


def _artifact(root: Path, stage: str) -> Path:
    latest = json.loads((root / "artifacts" / "latest" / "smoke.json").read_text())
    key = latest[stage]["key"]
    return root / "artifacts" / key[:2] / key


@pytest.mark.parametrize("change", list(CHANGES))
def test_any_change_the_engine_would_see_sends_the_command_to_the_engine(proj: Path, change: str) -> None:
    before = stamped(proj)
    edit, stale = CHANGES[change]
    if change.startswith("an artifact's output"):
        out = _artifact(proj, stale) / "out"
        os.chmod(out, 0o644)
        (_mtime_kept if change.endswith("restored") else lambda p, t: p.write_text(t))(out, out.read_text()[::-1])
    elif change.startswith("an artifact removed"):
        shutil.rmtree(_artifact(proj, stale))
    else:
        edit(proj)
    settle()
    out, err = status(proj)
    assert ANSWERED not in err and "fast path: " in err
    assert out == full(proj) != before
    assert re.search(rf"^stale +{re.escape(stale)}\b", out, re.M), out


def test_a_stale_status_is_replayed_too_until_the_next_change(proj: Path) -> None:
    _edit_param(proj)
    text = stamped(proj)
    assert "stale       leaf" in text and text == full(proj)
    spec = base_spec()
    write_spec(proj, spec)  # back to what was built
    settle()
    out, err = status(proj)
    assert ANSWERED not in err and "up to date  leaf" in out


def test_a_command_that_warned_or_ran_into_a_fresh_file_keeps_no_stamp(proj: Path) -> None:
    settle()
    (proj / ".palmcast" / "statcache.json").write_text("[1, 2]")  # damaged: the engine warns and rebuilds it
    p = cli_proc(proj, "status", extra_env=WHY)
    assert "damaged cache" in p.stderr and "no stamp kept: it wrote to stderr" in p.stderr
    settle()
    status(proj)
    (proj / "data" / "in.txt").write_text("input-v1\n")  # the same bytes, just written
    p = cli_proc(proj, "status", extra_env=WHY)
    assert "changed just before or during the command" in p.stderr and ANSWERED not in p.stderr


def test_another_environment_directory_or_target_is_another_command(proj: Path) -> None:
    stamped(proj)
    for args, extra in ((("leaf",), {}), ((), {"PALMCAST_SOME_SETTING": "1"}), (("--profile", "other"), {})):
        out, err = status(proj, *args, extra=extra)
        assert "no stamp for this command" in err, (args, extra, err)
        assert out == cli_proc(proj, "status", *args, extra_env={"PALMCAST_FASTPATH": "0", **extra}).stdout


def test_a_project_file_appearing_below_the_root_moves_the_root(proj: Path) -> None:
    (proj / "sub").mkdir()
    stamped(proj / "sub")
    write(proj, "sub/pipeline.yaml", "stages: {}\n")
    settle()
    p = cli_proc(proj / "sub", "status", extra_env=WHY)
    assert ANSWERED not in p.stderr


def test_an_engine_source_edited_is_seen(proj: Path, tmp_path: Path) -> None:
    engine = tmp_path / "engine-copy"
    shutil.copytree(REPO / "palmcast", engine / "palmcast", ignore=shutil.ignore_patterns("__pycache__"))
    compileall.compile_dir(engine, quiet=1)  # so no command opens a source: only its module's __file__ names it
    extra = {"PYTHONPATH": str(engine)}
    stamped(proj, extra=extra, cwd=engine)
    explain = engine / "palmcast" / "engine" / "explain.py"
    _mtime_kept(explain, explain.read_text().replace('"up to date"', '"up to date"  # edited'))
    settle()
    p = cli_proc(proj, "status", extra_env={**WHY, **extra}, cwd=engine)
    assert ANSWERED not in p.stderr and "explain.py" in p.stderr, p.stderr


def test_a_damaged_stamp_falls_back_to_the_engine(proj: Path) -> None:
    text = stamped(proj)
    for stamp in (proj / ".palmcast" / "fast").glob("status-*.bin"):
        stamp.write_bytes(b"\x00garbage")
    out, err = status(proj)
    assert "no stamp for this command" in err and out == text


def test_a_published_file_edited_is_seen(proj: Path) -> None:
    spec = base_spec()
    spec["stages"]["leaf"]["publish"] = {"out": "reports/{profile}/leaf.txt"}
    write_spec(proj, spec)
    assert cli_proc(proj, "run").returncode == 0
    stamped(proj, cmd="run")
    pub = proj / "reports" / "smoke" / "leaf.txt"
    _mtime_kept(pub, "tampered\n"[: len(pub.read_text())].ljust(len(pub.read_text()), "x"))
    settle()
    p = cli_proc(proj, "run", extra_env=WHY)
    assert p.returncode == 0 and ANSWERED not in p.stderr
    assert pub.read_text() == (_artifact(proj, "leaf") / "out").read_text()


def test_a_branch_switch_is_in_the_next_runs_record(proj: Path) -> None:
    write(proj, ".git/refs/heads/main", "a" * 40 + "\n")
    write(proj, ".git/refs/heads/work", "b" * 40 + "\n")
    head = write(proj, ".git/HEAD", "ref: refs/heads/main\n")
    stamped(proj, cmd="run")
    head.write_text("ref: refs/heads/work\n")  # read, never stat-ed: only the audit hook's note of the open names it
    settle()
    p = cli_proc(proj, "run", extra_env=WHY)
    assert p.returncode == 0 and ANSWERED not in p.stderr
    newest = max((proj / "runs").glob("*.json"), key=lambda q: q.name)
    assert json.loads(newest.read_text())["commit"] == "b" * 40


def test_the_roots_own_signature_is_vouched_for_and_its_ancestors_are_not(tmp_path: Path) -> None:
    from palmcast.engine import evidence

    root = tmp_path / "a" / "proj"
    root.mkdir(parents=True)
    r = evidence._Recorder("status", "")
    r.seen = {str(root), str(tmp_path / "a"), str(root / "pipeline.yaml"), str(root / ".palmcast" / "x"), str(root / "runs")}
    r.written = {str(root / "out.txt")}
    r.seen.add(str(root / "out.txt"))
    dirs = evidence._by_directory(r, str(root))
    assert "proj" in dirs[str(tmp_path / "a")] and "a" not in dirs.get(str(tmp_path), set())
    assert dirs[str(root)] == {"pipeline.yaml"}  # runs/ (each run adds a record) and what it wrote are left out
    assert str(root / ".palmcast") not in dirs


def test_an_answer_from_the_stamp_imports_none_of_the_engines_start_up(proj: Path) -> None:
    timing = {"PYTHONPROFILEIMPORTTIME": "1"}  # -X importtime: written by the interpreter, not through sys.stderr
    stamped(proj, extra=timing)
    p = cli_proc(proj, "status", extra_env={**WHY, **timing})
    assert ANSWERED in p.stderr
    imported = {line.split("|")[-1].strip() for line in p.stderr.splitlines() if line.startswith("import time:")}
    assert "palmcast.engine.fastpath" in imported
    assert not imported & {"argparse", "json", "pathlib", "typing", "re", "enum", "blake3", "yaml", "palmcast.engine.cli"}


def test_no_stamp_is_kept_where_stats_not_imports_are_the_cost(tmp_path: Path) -> None:
    from palmcast.engine import evidence

    r = evidence._Recorder("status", "")
    r.offered = {"root": str(tmp_path), "stdout": "", "record": None, "runs": None}
    r.batches = [(str(tmp_path), tuple(f"f{i}" for i in range(evidence.MAX_PATHS + 1)))]
    assert "beyond 20,000" in evidence._stamp(r)
