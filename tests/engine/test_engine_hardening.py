"""Issue 19: the stat caches see ctime, damaged caches and artifacts are recovered from,
stages cannot corrupt their inputs, and gc leaves a running plan's artifacts alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
from engine_helpers import built, cli, counts, env, run, write, write_spec

from palmcast.engine.hashing import RACY_NS
from palmcast.engine.store import Store


def _status(root, *args):
    code, out, err = cli(root, "status", "--json", *args)
    assert code == 0, err
    return {n: s["state"] for n, s in json.loads(out)["stages"].items()}


def _edit_keeping_size_and_mtime(p, old, new):
    assert len(old) == len(new)
    st = p.stat()
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new))
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))  # as `cp -p` / `touch -r` leave it
    assert p.stat().st_size == st.st_size and p.stat().st_mtime_ns == st.st_mtime_ns


EDITS = [  # (file, old, new, a stage that must go stale)
    ("data/in.txt", "input-v1", "input-v2", "gen"),  # an external input
    ("stages/leaf.py", 'count("leaf")', 'count("lefa")', "leaf"),  # a stage module
    ("lib/deep.py", "-deep1", "-deep2", "mid"),  # an imported helper
    ("data/template.txt", "T={}", "U={}", "gen"),  # a deps file
]


def _settle(root):
    """Wait until every file of the copy is older than the caches' racy window (mtime and ctime):
    only then do the stat and code caches keep entries, so only then is the ctime comparison used.
    (A ctime cannot be set back, so this waits; nothing is measured.)"""
    newest = max(max(p.lstat().st_mtime_ns, p.lstat().st_ctime_ns) for p in root.rglob("*"))
    while time.time_ns() - newest <= RACY_NS:
        time.sleep((RACY_NS - (time.time_ns() - newest)) / 1e9 + 0.01)


def _cached_sig(root, rel):
    """The (size, mtime, inode, ctime) the stat cache (data) or the code cache (source) holds for ``rel``."""
    if rel.endswith(".py"):
        e = json.loads((root / ".palmcast/codecache.json").read_text())["files"].get(rel)
    else:
        e = json.loads((root / ".palmcast/statcache.json").read_text())["entries"].get(str(root / rel))
    return None if e is None else tuple(e[:4])


@pytest.mark.parametrize("rel,old,new,stage", EDITS, ids=[e[0] for e in EDITS])
def test_in_place_edit_with_size_and_mtime_restored_is_seen(proj, rel, old, new, stage):
    _settle(proj)
    assert set(_status(proj).values()) == {"up-to-date"}  # warms the stat and code caches
    assert set(_status(proj).values()) == {"up-to-date"}
    st = (proj / rel).stat()
    # the file is cached: the next status compares its stat with this entry, ctime included
    assert _cached_sig(proj, rel) == (st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns)
    _edit_keeping_size_and_mtime(proj / rel, old, new)
    assert _status(proj)[stage] == "stale"
    assert stage in built(run(proj))


def _key(root, stage):
    return Store(root).latest("smoke")[stage]["key"]


DAMAGED = [  # (what, how to damage it) -> every command still works
    ("statcache", lambda r: (r / ".palmcast/statcache.json").write_text('{"v": 2, "entries": {"x": 3}}')),
    ("statcache-list", lambda r: (r / ".palmcast/statcache.json").write_text("[]")),
    ("codecache", lambda r: (r / ".palmcast/codecache.json").write_text('{"v": 2, "files": []}')),
    ("codecache-entry", lambda r: (r / ".palmcast/codecache.json").write_text('{"v": 2, "files": {"stages/gen.py": 5}}')),
    ("closures", lambda r: (r / ".palmcast/closures.json").write_text('{"v": 1, "closures": []}')),
    ("closures-entry", lambda r: (r / ".palmcast/closures.json").write_text(
        '{"v": 1, "closures": {"stages/gen.py\\u0000": {"files": [[1, 2]], "dirs": 3}}}')),
    ("spec-cache", lambda r: [p.write_text('{"v": 1, "data": [], "lines": {}}') for p in (r / ".palmcast/spec").glob("*.json")]),
    ("packages", lambda r: (r / ".palmcast/packages.json").write_text('{"v": 2, "maps": [{"stamp": {}, "python": 3, "map": {}}]}')),
    ("latest", lambda r: (r / "artifacts/latest/smoke.json").write_text('{"gen": []}')),
    ("run-record", lambda r: (r / "runs/99999999T000000000000Z-1.json").write_text('{"profile": "smoke", "stages": []}')),
]


@pytest.mark.parametrize("what,damage", DAMAGED, ids=[d[0] for d in DAMAGED])
def test_damaged_caches_and_records_are_discarded_with_one_warning(proj, what, damage):
    damage(proj)
    for args in (["status"], ["show", "gen"], ["run", "-q"], ["verify"], ["gc", "--dry-run"], ["run", "-q", "--force", "side"]):
        code, out, err = cli(proj, *args)
        assert code == 0, (args, err)
        assert "Traceback" not in err and all(line.startswith("palmcast: warning: ") for line in err.splitlines()), err
    code, out, err = cli(proj, "status")
    assert "stale" not in out  # rebuilt caches agree with the store


@pytest.mark.parametrize("manifest", ["[]", '{"key": "K", "outputs": {"out": 7}}', '{"key": "K", "outputs": []}', "{not json"])
def test_damaged_manifest_is_corrupt_to_verify_and_absent_to_run(proj, manifest):
    key = _key(proj, "leaf")
    m = Store(proj).path(key) / "manifest.json"
    os.chmod(m, 0o644)
    m.write_text(manifest.replace("K", key))
    code, out, err = cli(proj, "verify")
    assert code == 1 and f"CORRUPT  {m}: corrupt manifest" in err and "Traceback" not in err
    code, out, err = cli(proj, "show", "leaf")
    assert code == 1 and len(err.strip().splitlines()) == 1 and "corrupt manifest" in err
    assert _status(proj)["leaf"] == "stale"
    rec = run(proj)
    assert rec["_code"] == 0 and built(rec) == {"leaf"}, rec["_err"]
    assert "damaged" in rec["stages"]["leaf"]["reason"]
    assert cli(proj, "verify")[0] == 0


def test_a_resized_artifact_file_is_rebuilt_on_reuse(proj):
    key = _key(proj, "mid")
    f = Store(proj).path(key) / "out"
    os.chmod(f, 0o644)
    with open(f, "a") as fh:
        fh.write("tampered")
    rec = run(proj)
    assert rec["_code"] == 0 and "mid" in built(rec)
    assert "size differs from the manifest" in rec["stages"]["mid"]["reason"]
    assert cli(proj, "verify")[0] == 0


STAGE = """
def run(ctx):
    d = ctx.outputs["out"]
    d.mkdir()
    (d / "a.txt").write_text("A" * ctx.params["n"])
"""


def _publishing(root):
    write_spec(root, {"profiles": {"smoke": {"params": {"p": {"n": 3}}}},
                      "stages": {"rep": {"entry": "stages/s.py", "params": "p", "outputs": ["out"], "publish": "reports/{profile}"}}})
    write(root, "stages/s.py", STAGE)
    return root


def test_a_flipped_byte_is_never_published(tmp_path):
    root = _publishing(tmp_path)
    assert run(root)["_code"] == 0
    f = Store(root).path(_key(root, "rep")) / "out" / "a.txt"
    st = f.stat()
    os.chmod(f, 0o644)
    f.write_text("AAB")  # same size, mtime restored: only the digest tells
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    (root / "reports/smoke/a.txt").unlink()
    rec = run(root)
    assert rec["_code"] == 0 and built(rec) == {"rep"}, rec["_err"]
    assert "content differs from the manifest" in rec["stages"]["rep"]["reason"]
    assert (root / "reports/smoke/a.txt").read_text() == "AAA"


MODIFIER = """
def run(ctx):
    if ctx.name == "b":
        with open(ctx.inputs["x"], "a") as f:
            f.write("appended by b")
    ctx.outputs["out"].write_text(ctx.name)
"""


@pytest.mark.parametrize("how", ["append", "chmod-only"])
def test_a_stage_that_modifies_its_input_fails(tmp_path, how):
    stage = MODIFIER if how == "append" else MODIFIER.replace(
        'with open(ctx.inputs["x"], "a") as f:\n            f.write("appended by b")', "import os; os.chmod(ctx.inputs['x'], 0o600)")
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}},
                          "stages": {"a": {"entry": "stages/s.py", "outputs": ["out"]},
                                     "b": {"entry": "stages/s.py", "inputs": {"x": "a.out"}, "outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", stage)
    rec = run(tmp_path)
    if how == "chmod-only":  # metadata only, the bytes are the recorded ones: not a modification
        assert rec["_code"] == 0, rec["_err"]
        return
    assert rec["_code"] == 1 and rec["stages"]["b"]["action"] == "failed"
    assert "modified its input 'x'" in rec["stages"]["b"]["error"]
    # the damaged upstream artifact is rebuilt by the next run (and b fails again, honestly)
    rec = run(tmp_path)
    assert "a" in built(rec) and "damaged" in rec["stages"]["a"]["reason"]


def test_a_stage_that_chmods_its_external_input_is_no_modification(tmp_path):
    # the ctime changed, the bytes are the recorded digest's: compared against the input's own digest
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}},
                          "stages": {"b": {"entry": "stages/s.py", "inputs": {"x": "data/in.txt"}, "outputs": ["out"]}}})
    write(tmp_path, "data/in.txt", "x")
    write(tmp_path, "stages/s.py",
          "import os\n\ndef run(ctx):\n    os.chmod(ctx.inputs['x'], 0o600)\n    ctx.outputs['out'].write_text('y')\n")
    rec = run(tmp_path)
    assert rec["_code"] == 0, rec["_err"]
    assert rec["stages"]["b"]["action"] == "built"


HELD = """
import os, time
from pathlib import Path

def run(ctx):
    if "x" in ctx.inputs:  # b: say it is building, then wait for the test's go
        marks = Path(os.environ["PALMCAST_ROOT"]) / "marks"
        (marks / "b.building").write_text(str(os.getpid()))
        runner = os.getppid()
        while not (marks / "go").exists() and os.getppid() == runner:  # (no orphan spins on)
            time.sleep(0.01)
        ctx.outputs["out"].write_text(ctx.inputs["x"].read_text() + "!")
    else:
        ctx.outputs["out"].write_text(ctx.name + str(ctx.params["tag"]) + str(ctx.shard))

def merge(ctx):
    ctx.outputs["out"].write_text("".join(s["out"].read_text() for s in ctx.shard_outputs))
"""


@pytest.mark.timeout(180)
@pytest.mark.parametrize("shards", [0, 2], ids=["plain", "sharded"])
def test_gc_during_a_run_keeps_the_runs_fresh_artifacts(tmp_path, shards):
    # a --set run: its keys are in no profile's plan and it has no latest index yet, so only its
    # lease keeps a (published, read by the running b; sharded: its shards too) from gc
    a = {"entry": "stages/s.py", "params": "p", "outputs": ["out"], **({"shards": shards} if shards else {})}
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {"p": {"tag": 1}}}},
                          "stages": {"a": a,
                                     "b": {"entry": "stages/s.py", "params": "p", "inputs": {"x": "a.out"}, "outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", HELD)
    marks = tmp_path / "marks"
    marks.mkdir()
    p = subprocess.Popen([sys.executable, "-m", "palmcast.engine", "-C", str(tmp_path), "run", "-q", "--set", "p.tag=2"],
                         env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        while not (marks / "b.building").exists():  # rendezvous: a is published, b is building
            assert p.poll() is None, p.communicate()
            time.sleep(0.02)
        st = Store(tmp_path)
        a_keys = st.keys()
        assert len(a_keys) == 1 + shards, a_keys
        code, out, err = cli(tmp_path, "gc")
        assert code == 0 and "removed 0 artifacts" in out, out + err
        assert st.keys() == a_keys
        (marks / "go").write_text("")
        out, err = p.communicate()
    finally:
        (marks / "go").write_text("")
        if p.poll() is None:
            os.killpg(p.pid, 9)
    assert p.returncode == 0, err
    assert cli(tmp_path, "verify")[0] == 0
    assert not list((tmp_path / "artifacts/.leases").glob("*.json"))  # released at the end


def test_a_store_copied_without_mtimes_is_reused_not_rebuilt(proj):
    for p in (proj / "artifacts").rglob("*"):
        if p.is_file() and "latest" not in p.parts:
            os.utime(p, ns=(p.stat().st_atime_ns, p.stat().st_mtime_ns + 10**9))  # as `cp -r` leaves it
    assert set(_status(proj).values()) == {"up-to-date"}  # mtime alone: the bytes are checked, and match
    rec = run(proj)
    assert rec["_code"] == 0 and not built(rec)


SHARDED_LINKING = """
import os

def run(ctx):
    ctx.outputs["out"].mkdir()
    (ctx.outputs["out"] / f"part{ctx.shard.index}.txt").write_text("x" * (ctx.shard.index + 1))

def merge(ctx):
    ctx.outputs["out"].mkdir()
    for s in ctx.shard_outputs:  # hard links change the shards' ctime, not their bytes
        for f in sorted(s["out"].iterdir()):
            os.link(f, ctx.outputs["out"] / f.name)
"""


def test_a_merge_that_hard_links_its_shards_is_no_modification(tmp_path):
    # the smoke study's synthesize merge links its shards' videos: the ctime of a shard file
    # changes, its bytes do not; the shard's manifest is what the check compares with
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}},
                          "stages": {"gen": {"entry": "stages/s.py", "shards": 2, "outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", SHARDED_LINKING)
    rec = run(tmp_path)
    assert rec["_code"] == 0, rec["_err"]
    assert sorted(p.name for p in (Store(tmp_path).path(_key(tmp_path, "gen")) / "out").iterdir()) == \
        ["part0.txt", "part1.txt"]


def test_the_input_check_reads_each_upstream_manifest_once(tmp_path):
    # a merge that links thousands of shard files compares each against one manifest: read it once
    from palmcast.engine.hashing import hash_file
    from palmcast.engine.integrity import InputSnapshot

    d = tmp_path / "out"
    d.mkdir()
    files = {f"f{i}.txt": d / f"f{i}.txt" for i in range(50)}
    for p in files.values():
        p.write_text(p.name)
    snap = InputSnapshot({"shard 0 out": str(d)})
    for p in files.values():
        os.chmod(p, 0o600)  # ctime only, the bytes unchanged
    reads = []

    class FakeStore:
        def manifest(self, key):
            reads.append(key)
            return {"outputs": {"out": {"type": "dir", "files": {n: [p.stat().st_size, hash_file(str(p))]
                                                                 for n, p in files.items()}}}}

    assert snap.modified({"shard 0 out": {"key": "k", "output": "out"}}, FakeStore()) is None
    assert reads == ["k"]


def test_gc_removes_nothing_while_a_live_runs_lease_is_unreadable(proj):
    import fcntl

    assert run(proj, "--set", "leaf.k=5")["_code"] == 0  # a named run: gc --forget drops its artifacts
    lease = proj / "artifacts" / ".leases" / "1.unreadable.json"
    lease.write_text("{not json")
    fd = os.open(lease, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # held, as by a live run
    try:
        before = Store(proj).keys()
        code, out, err = cli(proj, "gc", "--forget", "smoke+*")
        assert code == 0 and "removed 0 artifacts" in out, out + err
        assert "unreadable lease of a running plan; gc keeps everything" in err
        assert Store(proj).keys() == before
    finally:
        os.close(fd)
        lease.unlink()
    code, out, err = cli(proj, "gc", "--forget", "smoke+*")
    assert code == 0 and "removed 0 artifacts" not in out and len(Store(proj).keys()) < len(before), out + err


def test_a_sharded_stage_whose_merge_is_gone_reuses_its_complete_shards(proj):
    # a run killed after the shards and before the merge leaves this state: only the merge reruns
    store = Store(proj)
    key = store.latest("smoke")["shardy"]["key"]
    with store.lock(key):
        store.remove(key)
    rec = run(proj)
    assert rec["_code"] == 0, rec["_err"]
    assert rec["stages"]["shardy"]["action"] == "built"
    assert counts(proj) == {"shardy#merge": 1}


def test_a_merge_waits_for_its_shard_with_a_worker_free(tmp_path):
    # -j 2 and one shard: a merge queued without the shard among its dependencies would take the
    # free worker while the shard waits (up to 5 s) for it, and find no shard output
    marker = tmp_path / "merge-started"
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}},
                          "stages": {"a": {"entry": "stages/s.py", "shards": 1, "outputs": ["out"]}}})
    write(tmp_path, "stages/s.py", f"""
        import os, time

        def run(ctx):
            for _ in range(100):
                if os.path.exists({str(marker)!r}):
                    break
                time.sleep(0.05)
            ctx.outputs["out"].write_text("shard")

        def merge(ctx):
            open({str(marker)!r}, "w").close()
            ctx.outputs["out"].write_text(ctx.shard_outputs[0]["out"].read_text())
        """)
    rec = run(tmp_path, "-j", "2")
    assert rec["_code"] == 0, rec["_err"]
    assert rec["stages"]["a"]["action"] == "built"

