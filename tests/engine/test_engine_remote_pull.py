"""A pull beside `gc`, and the pull of a sweep: what a pull places is leased while it runs (and,
under `run --pull`, until the run has taken its own lease), its temporary trees are not swept,
and `run --pull --sweep` / `push --sweep` cover every grid point. On a directory remote."""

from __future__ import annotations

import subprocess
import types
from pathlib import Path

import pytest
from engine_helpers import cli, counts, run
from remote_helpers import clone

from palmcast.engine import cli_remote, remote

SET = ("--set", "leaf.k=5")  # a leaf no profile builds: only a lease (or a run record) keeps it from gc


def _gc(root: Path) -> None:
    from palmcast.engine.gc import collect
    from palmcast.engine.project import Project

    collect(Project.open(root))


def _pushed(proj: Path, tmp_path: Path, *args: str) -> Path:
    """``proj`` built and pushed with ``args`` to a directory remote; a fresh clone of it with that remote."""
    assert cli(proj, "run", "-q", *args)[0] == 0
    r = tmp_path / "remote"
    r.mkdir()
    assert cli(proj, "remote", "add", "origin", str(r))[0] == 0
    code, out, err = cli(proj, "push", *args)
    assert code == 0, err
    c = clone(proj, tmp_path / "clone")
    assert cli(c, "remote", "add", "origin", str(r))[0] == 0
    return c


def test_gc_while_a_pull_runs_keeps_what_it_placed(proj: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    c = _pushed(proj, tmp_path, *SET)
    real = remote._finish
    calls: list[int] = []

    def finish_then_gc(*a: object) -> None:  # a gc between every two artifacts the pull publishes
        real(*a)
        _gc(c)
        calls.append(1)

    monkeypatch.setattr(remote, "_finish", finish_then_gc)
    code, out, err = cli(c, "pull", "--all", *SET)
    assert code == 0 and out.startswith("pulled 9 artifacts"), (out, err)
    assert len(calls) == 9  # leaf is not the last one: a gc ran after it was placed
    monkeypatch.undo()
    from palmcast.engine.project import Project

    project = Project.open(c)
    keyed = project.keymaker.keys(project.plan(None, list(SET[1:])))
    assert all(project.store.complete(k) for k in remote.unit_labels(keyed))  # shards too
    rec = run(c, *SET)
    assert rec["_code"] == 0 and counts(c) == {}, rec["_err"]


def test_gc_between_run_pulls_pull_and_its_run(proj: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    c = _pushed(proj, tmp_path, *SET)

    def pull_then_gc(*a: object, **kw: object) -> subprocess.CompletedProcess:
        p = subprocess.run(*a, **kw)  # the pull, in its child process
        _gc(c)  # then a gc, before the run takes its lease
        return p

    monkeypatch.setattr(cli_remote, "subprocess", types.SimpleNamespace(run=pull_then_gc))
    rec = run(c, "--pull", *SET)
    assert rec["_code"] == 0, rec["_err"]
    assert "refused" not in rec["_err"] and counts(c) == {}, (rec["_err"], counts(c))  # nothing rebuilt
    assert not list((c / "artifacts" / ".leases").glob("*.json"))  # both leases gone with the run


def test_run_pull_with_a_sweep_pulls_every_point(proj: Path, tmp_path: Path) -> None:
    sweep = ("--sweep", "leaf.k=5,6")
    c = _pushed(proj, tmp_path, *sweep)
    code, out, err = cli(c, "pull", "--sweep", "nope.x=1,2")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--sweep" in err, err
    code, out, err = cli(c, "run", "-q", "--pull", *sweep)
    assert code == 0, err
    assert "pulled 8 artifacts" in out, out  # the 6 shared stages and each point's leaf; not shardy's shards
    assert counts(c) == {}  # no point built anything
    assert "sweep: 2 points" in out
    code, out, err = cli(c, "pull", *sweep)
    assert code == 0 and out.startswith("pulled 0 artifacts"), (out, err)
