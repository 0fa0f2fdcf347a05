"""Remotes on a directory: `remote add/list/remove`, `push`, `pull`, `run --pull`, `status --remote`,
`gc --remote`, and the faults a shared cache meets (a push cut short, damaged or missing objects,
concurrent pushers). The same verbs against a real S3 server: test_engine_remote_s3.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from engine_helpers import cli, counts, env, run, write
from remote_helpers import clone, tree_bytes

from palmcast.engine import remote, remote_fs

ALL = {"gen", "mid", "leaf", "side", "fan[a]", "fan[b]", "shardy"}


def _remote(proj: Path, tmp_path: Path, name: str = "origin") -> Path:
    r = tmp_path / f"remote-{name}"
    r.mkdir(exist_ok=True)
    code, out, err = cli(proj, "remote", "add", name, str(r))
    assert code == 0, err
    return r


def _entries(r: Path) -> list[Path]:
    return sorted((r / "entries").rglob("*.json"))


def _objects(r: Path) -> list[Path]:
    return sorted(p for p in (r / "objects").rglob("*") if p.is_file())


def _cloned(proj: Path, tmp_path: Path, r: Path, name: str = "clone") -> Path:
    c = clone(proj, tmp_path / name)
    code, _out, err = cli(c, "remote", "add", "origin", str(r))
    assert code == 0, err
    return c


def _stage_outputs(root: Path) -> dict[str, dict[str, bytes]]:
    latest = root / "artifacts" / "latest" / "smoke"
    return {s.name: tree_bytes(s.resolve()) for s in sorted(latest.iterdir())} if latest.is_dir() else {}


def _without_manifests(t: dict[str, dict[str, bytes]]) -> dict[str, dict[str, bytes]]:
    return {s: {f: b for f, b in files.items() if f != "manifest.json"} for s, files in t.items()}


def test_remote_add_list_remove_and_bad_input(proj: Path, tmp_path: Path) -> None:
    r = _remote(proj, tmp_path)
    code, out, _ = cli(proj, "remote", "add", "second", "file://" + str(tmp_path / "b"), "--default")
    assert code == 0 and "(default)" in out
    code, out, _ = cli(proj, "remote", "list")
    assert out.splitlines() == [f"  origin  {r}", f"* second  {tmp_path / 'b'}"]
    bad = [
        (("remote", "add", "origin", str(r)), "remote 'origin' exists"),
        (("remote", "add", "-x", str(r)), ""),
        (("remote", "add", "a b", str(r)), "name 'a b'"),
        (("remote", "add", "k", "s3://AKIA:secret@bucket/p"), "credentials in a URL"),
        (("remote", "add", "k", "s3://"), "no bucket"),
        (("remote", "add", "k", str(r), "--endpoint-url", "http://h:1"), "applies to s3:// remotes only"),
        (("remote", "add", "k", "s3://b", "--endpoint-url", "ftp://h"), "expected http://HOST:PORT"),
        (("remote", "remove", "nope"), "no remote 'nope'"),
        (("push", "-r", "orgin"), "did you mean 'origin'"),
    ]
    for argv, msg in bad:
        code, out, err = cli(proj, *argv)
        assert code == 2, (argv, out, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
        assert msg in err, (argv, err)
    assert cli(proj, "remote", "remove", "second")[0] == 0
    code, out, _ = cli(proj, "remote", "list")
    assert out.splitlines() == [f"* origin  {r}"]  # the default moved to what is left
    assert "secret" not in (proj / ".palmcast" / "remotes.json").read_text()


def test_no_remote_configured_is_one_line(proj: Path) -> None:
    for argv in (("push",), ("pull",), ("status", "--remote"), ("gc", "--remote", "x")):
        code, out, err = cli(proj, *argv)
        assert code == 2 and err.count("\n") == 1, (argv, err)
        assert "remote" in err


def test_push_then_fresh_clone_run_pull_builds_nothing(proj: Path, tmp_path: Path) -> None:
    r = _remote(proj, tmp_path)
    code, out, err = cli(proj, "push")
    assert code == 0, err
    assert "pushed 9 artifacts" in out  # 7 stages and the 2 shards of shardy
    n_obj = len(_objects(r))
    code, out, _ = cli(proj, "push")
    assert "pushed 0 artifacts (0 new objects" in out and "9 already there" in out
    assert len(_objects(r)) == n_obj  # nothing sent twice

    c = _cloned(proj, tmp_path, r)
    code, out, _ = cli(c, "status", "--remote")
    assert all("remote 'origin' can supply it" in line for line in out.splitlines()), out
    rec = run(c, "--pull")
    assert rec["_code"] == 0, rec["_err"]
    assert all(s["action"] == "reused" for s in rec["stages"].values()), rec["stages"]
    assert counts(c) == {}  # no stage function ran
    assert _without_manifests(_stage_outputs(c)) == _without_manifests(_stage_outputs(proj))
    assert cli(c, "verify")[0] == 0
    # only what the run needs: shardy came whole, so its shards stayed on the remote
    assert not any((c / "artifacts").glob("*/*/out/0.txt"))
    r.rename(r.with_name("away"))  # every stage is here: pull asks the remote nothing (shards are not needed)
    code, out, err = cli(c, "pull")
    assert code == 0 and out.startswith("pulled 0 artifacts"), err
    r.with_name("away").rename(r)
    code, out, _ = cli(c, "pull", "--all")
    assert "pulled 2 artifacts" in out
    # the remote is never named in a key, manifest or run record
    for p in [*(c / "runs").glob("*.json"), *(c / "artifacts").glob("*/*/manifest.json")]:
        assert str(r) not in p.read_text() and "origin" not in p.read_text(), p


def test_plain_status_never_asks_the_remote(proj: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (proj / "data" / "in.txt").write_text("changed\n")  # stale stages: status has something to say
    code, _, err = cli(proj, "remote", "add", "gone", str(tmp_path / "not-there"))
    assert code == 0, err

    def refuse(*a: object, **kw: object) -> None:
        raise AssertionError("status opened the remote")

    monkeypatch.setattr(remote_fs, "open_backend", refuse)
    code, out, err = cli(proj, "status")
    assert code == 0 and err == "" and "stale       gen" in out
    monkeypatch.undo()
    code, out, err = cli(proj, "status", "--remote")
    assert code == 1 and err.strip() == (f"palmcast: remote 'gone' ({tmp_path / 'not-there'}): cannot be reached: "
                                         f"{tmp_path / 'not-there'} is not a directory (create it, or mount it)")


def test_unreachable_remote_run_pull_builds_locally(proj: Path, tmp_path: Path) -> None:
    c = clone(proj, tmp_path / "c")
    assert cli(c, "remote", "add", "gone", str(tmp_path / "not-there"))[0] == 0
    code, _out, err = cli(c, "pull")
    assert code == 1 and len(err.strip().splitlines()) == 1 and "remote 'gone'" in err and "cannot be reached" in err
    rec = run(c, "--pull")
    assert rec["_code"] == 0 and "cannot be reached" in rec["_err"] and "building what is missing locally" in rec["_err"]
    assert {n for n, s in rec["stages"].items() if s["action"] == "built"} == ALL


def test_push_cut_short_leaves_no_entry_then_completes(proj: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    r = _remote(proj, tmp_path)
    monkeypatch.setattr(remote, "BATCH_BYTES", 1)  # one object a batch: the failure lands between them
    real = remote_fs.DirBackend.put_many
    calls = {"n": 0}

    def dying(self: remote_fs.DirBackend, items: dict[str, bytes]) -> None:
        calls["n"] += 1
        if calls["n"] == 4:
            raise self.fail("write failed: Input/output error (the mount went away)")
        real(self, items)

    monkeypatch.setattr(remote_fs.DirBackend, "put_many", dying)
    code, _out, err = cli(proj, "push")
    assert code == 1 and err.strip().splitlines() == [
        f"palmcast: remote 'origin' ({r}): write failed: Input/output error (the mount went away)"]
    assert len(_objects(r)) == 3 and _entries(r) == []  # objects first: no artifact visible yet
    monkeypatch.setattr(remote_fs.DirBackend, "put_many", real)
    code, out, err = cli(proj, "push")
    assert code == 0 and "pushed 9 artifacts" in out, err
    c = _cloned(proj, tmp_path, r)
    rec = run(c, "--pull")
    assert rec["_code"] == 0 and counts(c) == {}, rec["_err"]


def _object_of(proj: Path, stage: str) -> Path:
    """The remote object holding the first output file of ``stage`` in ``proj``'s store."""
    m = json.loads((proj / "artifacts" / "latest" / "smoke" / stage / "manifest.json").read_text())
    (_size, digest), = [(o["size"], o["digest"]) for o in m["outputs"].values()]
    return Path(remote.object_name(digest))


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete"])
def test_damaged_remote_object_is_refused_and_rebuilt(proj: Path, tmp_path: Path, damage: str) -> None:
    r = _remote(proj, tmp_path)
    assert cli(proj, "push")[0] == 0
    obj = r / _object_of(proj, "leaf")
    data = obj.read_bytes()
    if damage == "flip":
        obj.write_bytes(bytes([data[0] ^ 1]) + data[1:])
    elif damage == "truncate":
        obj.write_bytes(data[:-1])
    else:
        obj.unlink()
    c = _cloned(proj, tmp_path, r)
    rec = run(c, "--pull")
    assert rec["_code"] == 0, rec["_err"]
    refused = [line for line in rec["_err"].splitlines() if "refused" in line and line.startswith("palmcast:")]
    why = "is missing on the remote" if damage == "delete" else "the remote's bytes differ from the manifest digest"
    assert len(refused) == 1 and refused[0].startswith(f"palmcast: remote 'origin' ({r}): refused leaf (") \
        and why in refused[0] and refused[0].endswith("building it locally"), rec["_err"]
    assert {n for n, s in rec["stages"].items() if s["action"] == "built"} == {"leaf"}
    assert counts(c) == {"leaf": 1}
    assert _stage_outputs(c)["leaf"]["out"] == _stage_outputs(proj)["leaf"]["out"]
    assert cli(c, "verify")[0] == 0


def test_damaged_entry_is_refused(proj: Path, tmp_path: Path) -> None:
    r = _remote(proj, tmp_path)
    assert cli(proj, "push")[0] == 0
    key = json.loads((proj / "artifacts" / "latest" / "smoke.json").read_text())["mid"]["key"]
    e = r / remote.entry_name(key)
    e.write_bytes(e.read_bytes()[:-40])
    c = _cloned(proj, tmp_path, r)
    rec = run(c, "--pull")
    assert rec["_code"] == 0
    assert "refused mid" in rec["_err"] and "truncated or damaged" in rec["_err"]
    assert counts(c) == {"mid": 1}


def test_half_the_remote_missing_pulls_the_rest_and_builds(proj: Path, tmp_path: Path) -> None:
    r = _remote(proj, tmp_path)
    assert cli(proj, "push")[0] == 0
    latest = json.loads((proj / "artifacts" / "latest" / "smoke.json").read_text())
    gone = {"gen", "fan[a]", "side"}
    for s in gone:
        (r / remote.entry_name(latest[s]["key"])).unlink()
    c = _cloned(proj, tmp_path, r)
    code, out, _ = cli(c, "status", "--remote")
    supplied = {line.split()[1] for line in out.splitlines() if "can supply" in line}
    assert supplied == ALL - gone
    rec = run(c, "--pull")
    assert rec["_code"] == 0 and "refused" not in rec["_err"], rec["_err"]
    assert {n for n, s in rec["stages"].items() if s["action"] == "built"} == gone
    assert set(counts(c)) == {"gen", "fan[a]", "side"}
    assert _without_manifests(_stage_outputs(c)) == _without_manifests(_stage_outputs(proj))


def test_concurrent_pushers_leave_one_valid_entry(proj: Path, tmp_path: Path) -> None:
    r = _remote(proj, tmp_path)
    other = tmp_path / "other"
    import shutil

    shutil.copytree(proj, other, symlinks=True)  # a second clone with the same keys, built apart
    procs = [subprocess.Popen([sys.executable, "-m", "palmcast.engine", "-C", str(p), "push"], env=env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for p in (proj, other) * 2]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert len(_entries(r)) == 9
    assert not list(r.rglob("*.tmp.*"))
    for e in _entries(r):
        assert not isinstance(remote.open_envelope(e.stem, e.read_bytes()), str), e
    c = _cloned(proj, tmp_path, r)
    rec = run(c, "--pull")
    assert rec["_code"] == 0 and counts(c) == {} and "refused" not in rec["_err"]


def test_gc_remote_removes_only_what_no_record_names(proj: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from palmcast.engine import remote_gc

    r = _remote(proj, tmp_path)
    assert cli(proj, "push")[0] == 0
    stranger = tmp_path / "stranger"  # another project on the same remote: other data, other keys
    import shutil

    shutil.copytree(proj, stranger, symlinks=True)
    write(stranger, "data/in.txt", "someone else's\n")
    assert run(stranger)["_code"] == 0
    assert cli(stranger, "push")[0] == 0
    theirs = {e.stem for e in _entries(r)} - {e.stem for e in _entries(r) if (proj / "artifacts" / e.stem[:2] / e.stem).is_dir()}
    assert len(theirs) == 8  # every unit downstream of the data (shardy and its 2 shards too); side is shared
    code, out, _ = cli(proj, "gc", "--remote", "origin", "--dry-run")
    assert code == 0 and {line.split()[-1] for line in out.splitlines()[:-1]} == theirs
    assert "no run record of this project names" in out.splitlines()[-1]
    assert len(_entries(r)) == 9 + len(theirs)  # a dry run removes nothing
    code, out, _ = cli(proj, "gc", "--remote", "origin")
    assert f"removed {len(theirs)} entries and 0 objects" in out  # their objects are younger than the grace
    monkeypatch.setattr(remote_gc, "GRACE_S", -1.0)
    code, out, _ = cli(proj, "gc", "--remote", "origin")
    assert "removed 0 entries and" in out and " 0 objects" not in out
    assert {e.stem for e in _entries(r)} & theirs == set()
    c = _cloned(proj, tmp_path, r)
    rec = run(c, "--pull")
    assert rec["_code"] == 0 and counts(c) == {} and "refused" not in rec["_err"]  # this project's all there
    assert cli(proj, "gc", "-n")[0] == 0  # a plain gc never touches the remote
    assert len(_entries(r)) == 9


def _many_files_project(root: Path) -> Path:
    """One stage writing 40 small files (they travel in a pack) and one of 300 KB (a loose object)."""
    from engine_helpers import write_spec

    root.mkdir()
    write_spec(root, {"profiles": {"smoke": {"params": {"many": {"n": 40}}}},
                      "stages": {"many": {"params": "many", "outputs": ["files"]}, "after": {"inputs": {"x": "many.files"}, "outputs": ["n"]}}})
    write(root, "stages/many.py", """
        def run(ctx):
            d = ctx.outputs["files"]
            (d / "sub").mkdir(parents=True)
            for i in range(ctx.params["n"]):
                (d / "sub" / f"{i}.txt").write_text(f"file {i}\\n" * (i + 1))
            (d / "big.bin").write_bytes(bytes(range(256)) * 1200)
        """)
    write(root, "stages/after.py", """
        def run(ctx):
            ctx.outputs["n"].write_text(str(sum(1 for p in ctx.inputs["x"].rglob("*") if p.is_file())))
        """)
    assert run(root)["_code"] == 0
    return root


@pytest.mark.parametrize("damage", [None, "flip-in-pack", "pack-gone", "truncate-pack"])
def test_small_files_travel_in_packs(tmp_path: Path, damage: str | None) -> None:
    src = _many_files_project(tmp_path / "src")
    r = _remote(src, tmp_path)
    code, out, err = cli(src, "push")
    assert code == 0 and "pushed 2 artifacts (3 new objects" in out, (out, err)  # a pack, big.bin, after's n
    packs = sorted(p for p in (r / "packs").rglob("*") if p.is_file())
    assert len(packs) == 1
    if damage == "flip-in-pack":
        b = packs[0].read_bytes()
        packs[0].write_bytes(b[:100] + bytes([b[100] ^ 1]) + b[101:])
    elif damage == "pack-gone":
        packs[0].unlink()
    elif damage == "truncate-pack":
        packs[0].write_bytes(packs[0].read_bytes()[:-5])
    c = _cloned(src, tmp_path, r)
    rec = run(c, "--pull")
    assert rec["_code"] == 0, rec["_err"]
    built_here = {n for n, s in rec["stages"].items() if s["action"] == "built"}
    if damage is None:
        assert built_here == set() and "refused" not in rec["_err"]
    else:
        lines = [ln for ln in rec["_err"].splitlines() if ln.startswith("palmcast:") and "refused many" in ln]
        why = "pack is missing on the remote" if damage == "pack-gone" else "the remote's bytes differ from the manifest digest"
        assert len(lines) == 1 and why in lines[0], rec["_err"]
        assert built_here == {"many"}
    assert tree_bytes(c / "artifacts" / "latest" / "smoke" / "many" / "files") == \
        tree_bytes(src / "artifacts" / "latest" / "smoke" / "many" / "files")
    assert cli(c, "verify")[0] == 0
