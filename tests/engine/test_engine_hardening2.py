"""Issue 34: the store vouches for what it reuses, publish cannot write through links, a killed
gc leaves no half-removed artifact, and the smaller one-line refusals (special files, hard
links, publish_roots, absent absolute deps, a full disk naming its file).

Each test here failed on the main of the issue's date (checked against its code)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from engine_helpers import REPO, cli, env, run
from mini_project import SPEC, write_mini

from palmcast.engine.store import Store

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def mini_built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = write_mini(tmp_path_factory.mktemp("mini") / "proj")
    rec = run(root)
    assert rec["_code"] == 0, rec["_err"]
    return root


@pytest.fixture
def mini(mini_built: Path, tmp_path: Path) -> Path:
    import shutil

    root = tmp_path / "proj"
    shutil.copytree(mini_built, root, symlinks=True)
    (root / ".palmcast" / "checked.bin").unlink(missing_ok=True)  # no check has vouched for anything
    return root


def _key(root: Path, stage: str) -> str:
    return Store(root).latest("smoke")[stage]["key"]


def _art(root: Path, stage: str) -> Path:
    return Store(root).path(_key(root, stage))


def _states(root: Path) -> dict[str, str]:
    code, out, err = cli(root, "status", "--json")
    assert code == 0, err
    return {n: s["state"] for n, s in json.loads(out)["stages"].items()}


def _edit_in_place(p: Path) -> None:
    """Change one byte, keeping the size, and put the mtime back (``touch -r``)."""
    st = p.stat()
    os.chmod(p, 0o644)
    data = bytearray(p.read_bytes())
    data[0] ^= 0x01
    p.write_bytes(bytes(data))
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert p.stat().st_size == st.st_size and p.stat().st_mtime_ns == st.st_mtime_ns


# ------------------------------------------------------------------ item 1: the store vouches


def test_an_edit_with_size_and_mtime_restored_before_any_check_is_not_reused(mini):
    clean = (mini / "reports/smoke/out.txt").read_text()
    f = _art(mini, "make") / "d" / "f0.txt"
    _edit_in_place(f)
    assert _states(mini)["make"] == "stale"  # on main: up-to-date (only size and mtime were compared)
    code, out, err = cli(mini, "verify")
    assert code == 1 and str(f) in out + err
    rec = run(mini, "--force", "use")  # on main: use read the damaged file and report published it
    assert rec["_code"] == 0, rec["_err"]
    assert rec["stages"]["make"]["action"] == "built" and "damaged" in rec["stages"]["make"]["reason"]
    assert str(f) in rec["stages"]["make"]["reason"]  # one line saying which file and why
    assert (mini / "reports/smoke/out.txt").read_text() == clean
    assert cli(mini, "verify")[0] == 0
    assert not list((Store(mini).base / ".tmp").glob("*.old"))  # the damaged artifact it replaced is gone


@pytest.mark.parametrize("where", ["d", "d/sub", ""])
def test_an_extra_file_inside_an_artifact_is_seen_and_rebuilt(mini, where):
    base = _art(mini, "make")
    extra = base / where / "extra" if where else base / "extra"
    os.chmod(extra.parent, 0o755)
    extra.write_text("zz\n")
    assert _states(mini)["make"] == "stale"  # on main: up-to-date, for ever
    rec = run(mini)
    assert rec["stages"]["make"]["action"] == "built" and f"{extra}: not in the manifest" in rec["stages"]["make"]["reason"]
    assert cli(mini, "verify")[0] == 0  # on main verify kept reporting it after every run


def test_publish_checks_a_directory_output_for_files_the_manifest_lacks(mini):
    # The check before a copy out of the store, on its own: the store's damage check would see the
    # extra file first in a run, so only this reaches integrity.published_damage's listing
    from palmcast.engine.hashing import StatCache
    from palmcast.engine.integrity import published_damage

    store, key = Store(mini), _key(mini, "make")
    assert published_damage(store, key, "d", StatCache(None)) is None
    extra = store.path(key) / "d" / "sub" / "extra"
    os.chmod(extra.parent, 0o755)
    extra.write_text("zz\n")
    assert published_damage(store, key, "d", StatCache(None)) == f"{extra}: not in the manifest"


def test_publish_checks_every_files_digest_through_the_stat_cache(mini):
    from palmcast.engine.hashing import StatCache
    from palmcast.engine.integrity import published_damage

    store, key = Store(mini), _key(mini, "make")
    f = store.path(key) / "d" / "sub" / "f2.txt"
    _edit_in_place(f)  # same size and mtime: only the digest tells
    assert published_damage(store, key, "d", StatCache(None)) == f"{f}: content differs from the manifest"


def test_publish_of_an_output_the_manifest_lacks_is_refused(mini):
    from palmcast.engine.hashing import StatCache
    from palmcast.engine.integrity import published_damage

    store, key = Store(mini), _key(mini, "make")
    assert published_damage(store, key, "e", StatCache(None)) == f"{store.path(key)}: the manifest has no output 'e'"


@pytest.mark.parametrize("kind", ["dir", "file"])
def test_publishing_again_leaves_nothing_beside_it(tmp_path, kind):
    from palmcast.engine.hashing import StatCache
    from palmcast.engine.publish import publish_output

    dest = tmp_path / "reports" / "out"
    for v in "12":
        src = tmp_path / f"src{v}"
        (src / "sub").mkdir(parents=True)
        (src / "sub" / "f").write_text(v)
        assert publish_output(src if kind == "dir" else src / "sub" / "f", dest, StatCache(None))
    assert (dest / "sub" / "f" if kind == "dir" else dest).read_text() == "2"
    assert sorted(p.name for p in dest.parent.iterdir()) == ["out"]  # no .out.*.old left


def test_publish_reports_a_damaged_manifest_in_one_line(mini):
    from palmcast.engine.hashing import StatCache
    from palmcast.engine.integrity import published_damage

    store, key = Store(mini), _key(mini, "make")
    m = store.path(key) / "manifest.json"
    os.chmod(m.parent, 0o755)
    os.chmod(m, 0o644)
    m.write_text("{not json")
    problem = published_damage(store, key, "d", StatCache(None))
    assert problem is not None and problem.startswith(f"{m}: corrupt manifest (") and "; " not in problem


@pytest.mark.parametrize("entry", [[3], [3, "d", 0], ["3", "d"], [3, 4], (3, "d"), "3d"])
def test_a_manifest_file_list_entry_of_the_wrong_shape_is_a_problem(entry):
    from palmcast.engine.store import manifest_problem

    good = {"key": "k", "outputs": {"d": {"type": "dir", "digest": "x", "files": {"a": [3, "d"]}}}}
    assert manifest_problem(good, "k") is None
    bad = json.loads(json.dumps(good))
    bad["outputs"]["d"]["files"]["b"] = entry
    assert manifest_problem(bad, "k") == "output 'd' has no file list"


@pytest.mark.parametrize("size", [None, "3", 3.0])
def test_a_file_output_without_an_integer_size_is_a_problem(size):
    from palmcast.engine.store import manifest_problem

    o = {"type": "file", "digest": "x", **({} if size is None else {"size": size})}
    assert manifest_problem({"key": "k", "outputs": {"f": {**o, "size": 3}}}, "k") is None
    assert manifest_problem({"key": "k", "outputs": {"f": o}}, "k") == "output 'f' has no size"


@pytest.mark.parametrize("files", [None, [], [["a", 3, "d"]], "a"])
def test_a_manifest_file_list_that_is_not_a_mapping_is_a_problem(files):
    from palmcast.engine.store import manifest_problem

    m = {"key": "k", "outputs": {"d": {"type": "dir", "digest": "x", "files": files}}}
    assert manifest_problem(m, "k") == "output 'd' has no file list"


def test_a_file_replaced_by_a_symlink_to_the_same_bytes_is_not_reused(mini, tmp_path):
    f = _art(mini, "use") / "out"
    copy = tmp_path / "copy"
    copy.write_bytes(f.read_bytes())
    os.chmod(f.parent, 0o755)
    f.unlink()
    f.symlink_to(copy)
    assert _states(mini)["use"] == "stale"
    code, out, err = cli(mini, "verify")
    assert code == 1 and f"{f}: a symlink" in out + err  # on main verify followed it and said nothing


def test_a_vouched_artifact_still_passes_on_signatures_alone(mini):
    time.sleep(0.15)  # older than the racy window, so the first check may be remembered
    assert set(_states(mini).values()) == {"up-to-date"}  # hashes every file once, records them
    store = Store(mini, mini / ".palmcast")
    k = _key(mini, "make")
    assert store.checked.passes(os.fspath(store.base), k)  # the next check reads no manifest
    os.chmod(store.path(k) / "d", 0o755)
    (store.path(k) / "d" / "new").write_text("n")
    assert not Store(mini, mini / ".palmcast").checked.passes(os.fspath(store.base), k)  # a directory's signature moved


# ------------------------------------------------------------------ item 2: publish and links


@pytest.mark.parametrize("target", [".", "stages", "artifacts", "data"])
def test_publish_never_writes_through_a_symlinked_directory_inside_the_project(mini_built, tmp_path, target):
    root = write_mini(tmp_path / "p", SPEC.replace("reports/{profile}/out.txt", "reports/pipeline.yaml"))
    before = {p: p.read_bytes() for p in [root / "pipeline.yaml", *(root / "stages").iterdir(), root / "data/in.txt"]}
    (root / "artifacts").mkdir()
    (root / "reports").symlink_to(target)
    rec = run(root)
    assert rec["_code"] == 1
    err = rec["stages"]["report"]["error"]
    assert f"{root / 'reports'} is a symlink" in err and "not published" in err
    assert {p: p.read_bytes() for p in before} == before  # on main: reports -> . replaced pipeline.yaml
    assert not (root / "artifacts" / "pipeline.yaml").exists() and not (root / "stages" / "pipeline.yaml").exists()


def test_publish_refuses_a_symlink_deeper_on_the_way(mini):
    (mini / "reports/smoke/out.txt").unlink()
    (mini / "reports/smoke").rmdir()
    (mini / "reports/smoke").symlink_to(mini / "stages")
    rec = run(mini)
    assert rec["_code"] == 1 and f"{mini / 'reports/smoke'} is a symlink" in rec["stages"]["report"]["error"]
    assert not (mini / "stages/out.txt").exists()


STAGE_WRITES = """
import os
def run(ctx):
    {body}
"""


def _one_stage(tmp_path: Path, body: str, extra: str = "") -> Path:
    root = tmp_path / "one"
    (root / "stages").mkdir(parents=True)
    (root / "pipeline.yaml").write_text(textwrap.dedent(f"""
        profiles:
          smoke: {{}}
        stages:
          a:
            outputs: [out]
        {textwrap.indent(extra, '    ')}
        """))
    (root / "stages/a.py").write_text(STAGE_WRITES.format(body=body))
    return root


def test_a_fifo_output_is_one_line(tmp_path):
    root = _one_stage(tmp_path, 'os.mkfifo(ctx.outputs["out"])')
    rec = run(root)
    assert rec["_code"] == 1
    err = rec["stages"]["a"]["error"]
    assert "output 'out' is a FIFO" in err and "NotADirectoryError" not in err and "\n" not in err


def test_a_fifo_inside_an_output_directory_is_refused(tmp_path):
    root = _one_stage(tmp_path, 'd = ctx.outputs["out"]; d.mkdir(); (d / "a").write_text("x"); os.mkfifo(d / "p")')
    rec = run(root)
    assert rec["_code"] == 1 and "contains a FIFO" in rec["stages"]["a"]["error"]


def test_a_hard_link_to_a_file_outside_the_project_is_refused_and_left_writable(tmp_path):
    outside = tmp_path / "outside.txt"
    outside.write_text("mine\n")
    os.chmod(outside, 0o644)
    root = _one_stage(tmp_path, f'os.link({str(outside)!r}, ctx.outputs["out"])')
    rec = run(root)
    assert rec["_code"] == 1 and "hard link to a file outside the build" in rec["stages"]["a"]["error"]
    assert outside.stat().st_mode & 0o200  # on main the engine made it read-only


def test_a_merge_may_still_hard_link_its_shards_files(tmp_path):
    root = tmp_path / "sh"
    (root / "stages").mkdir(parents=True)
    (root / "pipeline.yaml").write_text("profiles:\n  smoke: {}\nstages:\n  a:\n    outputs: [d]\n    shards: 2\n")
    (root / "stages/a.py").write_text(textwrap.dedent("""
        import os
        def run(ctx):
            ctx.outputs["d"].mkdir()
            (ctx.outputs["d"] / f"{ctx.shard.index}.txt").write_text(str(ctx.shard.index))
        def merge(ctx):
            ctx.outputs["d"].mkdir()
            for so in ctx.shard_outputs:
                for f in so["d"].iterdir():
                    os.link(f, ctx.outputs["d"] / f.name)  # as the synthesize merge does
        """))
    rec = run(root)
    assert rec["_code"] == 0, rec
    assert cli(root, "verify")[0] == 0


@pytest.mark.parametrize("dev", ["/dev/urandom", "/dev/zero"])
@pytest.mark.parametrize("where", ["deps", "inputs"])
def test_devices_as_deps_or_inputs_are_one_line(tmp_path, dev, where):
    extra = f"deps: [{dev}]" if where == "deps" else f"inputs: {{src: {dev}}}"
    root = _one_stage(tmp_path, 'ctx.outputs["out"].write_text("x")', extra)
    code, out, err = cli(root, "status")  # on main: /dev/zero hung hashing, /dev/urandom "Not a directory"
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert dev in err and "character device" in err and "Traceback" not in err


def test_a_fifo_as_an_input_is_one_line(tmp_path):
    root = _one_stage(tmp_path, 'ctx.outputs["out"].write_text("x")', "inputs: {src: data/p}")
    (root / "data").mkdir()
    os.mkfifo(root / "data/p")
    code, out, err = cli(root, "status")
    assert code == 2 and "data/p is a FIFO" in err and len(err.strip().splitlines()) == 1


def test_an_absent_absolute_dep_says_it_does_not_exist(tmp_path):
    root = _one_stage(tmp_path, 'ctx.outputs["out"].write_text("x")', "deps: [/nonexistent/file.txt]")
    code, out, err = cli(root, "status")
    assert code == 2 and "/nonexistent/file.txt does not exist" in err and "under" not in err


def test_publish_roots_dot_is_refused_as_a_root(tmp_path):
    root = write_mini(tmp_path / "p", "publish_roots: ['.']\n" + SPEC)
    code, out, err = cli(root, "status")
    assert code == 2 and "publish_roots.0" in err and "may not be a publish root" in err  # on main: "outside ... (./)"


# ------------------------------------------------------------------ item 3: a killed gc

KILL_GC = """
import os, signal, sys
real, n = os.unlink, [0]
def unlink(p, *a, **k):
    n[0] += 1
    if n[0] == int(sys.argv[2]):
        os.kill(os.getpid(), signal.SIGKILL)
    return real(p, *a, **k)
os.unlink = unlink
from palmcast.engine.cli import entry
sys.exit(entry(["-C", sys.argv[1], "gc"]))
"""


@pytest.mark.parametrize("at", [2, 5, 8])  # the 2nd, 5th, 8th unlink: inside an artifact (before the 1st nothing is gone)
def test_a_sigkilled_gc_leaves_no_half_removed_artifact(mini, at):
    (mini / "pipeline.yaml").write_text(SPEC.replace("n: 3", "n: 4"))  # make, use, report: new keys
    assert run(mini)["_code"] == 0
    old = sorted(Store(mini).keys())
    p = subprocess.run([sys.executable, "-c", KILL_GC, str(mini), str(at)], env=env(), cwd=REPO, capture_output=True, text=True)
    assert p.returncode == -9, p.stderr  # killed while removing
    code, out, err = cli(mini, "verify")
    assert code == 0, out + err  # on main: "CORRUPT ...: missing" until a gc completes
    assert set(Store(mini).keys()) <= set(old)
    assert cli(mini, "gc")[0] == 0 and cli(mini, "verify")[0] == 0
    assert not any((Store(mini).base / ".tmp").glob("*.gone")) if (Store(mini).base / ".tmp").is_dir() else True


# ------------------------------------------------------------------ item 6: a full disk names the file


def test_a_full_disk_names_the_file(mini, monkeypatch):
    import errno

    from palmcast.engine import atomic

    class Full:
        def __init__(self, *a, **k):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as write() raises it: no file name

    monkeypatch.setattr(atomic, "open", Full, raising=False)
    (mini / "pipeline.yaml").write_text(SPEC.replace("k: 1", "k: 2"))
    code, out, err = cli(mini, "run", "-q")
    lines = [x for x in err.splitlines() if "No space left on device" in x and "warning" not in x]
    assert code != 0 and lines, err
    assert all(": No space left on device" in x and x.split(": ")[1].startswith("/") for x in lines), lines
