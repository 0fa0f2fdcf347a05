"""The per-directory tree cache (palmcast/engine/treecache.py): same digests as the plain
definition, nothing re-read when nothing changed, and every change seen — an in-place edit
with the size and mtime restored included, although the directory's own stat does not change."""

from __future__ import annotations

import os
import time

import pytest

from palmcast.engine.hashing import RACY_NS, StatCache, digest_json
from palmcast.engine.treecache import prune

NAMES = ["a.txt", "a/b", "a/c/d", "a0", "a-b/k", "é/ü.bin", 'q"uote', "back\\slash", "z/y/x", "tab\tname", "A"]


def settle():
    time.sleep(RACY_NS / 1e9 + 0.05)  # past the racy window: the caches may trust what they saw


def make_tree(root, names=NAMES):
    for rel in names:
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(f"content of {rel}")
    (root / "empty" / "deeper").mkdir(parents=True)


def plain(root):
    """The definition: BLAKE3 of the canonical JSON of the sorted [relpath, size, digest] list."""
    return digest_json(StatCache(None).tree(root))


def fresh(tmp_path):
    return StatCache(tmp_path / "cache" / "statcache.json")


def digest(tmp_path, root):
    c = fresh(tmp_path)
    d = c.path_digest(root)
    c.save()
    return d, c.hashed_bytes


@pytest.fixture
def tree(tmp_path):
    root = tmp_path / "t"
    make_tree(root)
    settle()
    digest(tmp_path, root)  # cold: every file hashed and recorded
    return root


def test_tree_digest_equals_the_definition_for_awkward_names(tmp_path):
    root = tmp_path / "t"
    make_tree(root)
    assert fresh(tmp_path).path_digest(root) == plain(root)


def test_warm_tree_reads_no_file_and_writes_no_cache(tmp_path, tree):
    d, hashed = digest(tmp_path, tree)
    assert d == plain(tree) and hashed == 0
    files = list((tmp_path / "cache" / "trees").iterdir())
    assert len(files) == 1
    mtime = files[0].stat().st_mtime_ns
    assert digest(tmp_path, tree) == (d, 0)
    assert files[0].stat().st_mtime_ns == mtime  # nothing changed: nothing rewritten


def test_in_place_edit_with_size_and_mtime_restored_is_seen_though_the_directory_is_unchanged(tmp_path, tree):
    f = tree / "a" / "c" / "d"
    before_dir, st = os.stat(f.parent), f.stat()
    before, _ = digest(tmp_path, tree)
    f.write_text(f.read_text().replace("content", "CONTENT"))
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))  # as `touch -r` / `cp -p` leave it
    after_dir = os.stat(f.parent)
    # the directory's own signature cannot tell (so it may never stand for its files' contents) ...
    assert (after_dir.st_mtime_ns, after_dir.st_ctime_ns, after_dir.st_ino) == (
        before_dir.st_mtime_ns, before_dir.st_ctime_ns, before_dir.st_ino)
    # ... the file's ctime does
    d, hashed = digest(tmp_path, tree)
    assert d != before and d == plain(tree) and hashed == st.st_size


@pytest.mark.parametrize("change", ["add", "remove", "rename", "dir-to-file", "new-subdir", "touch"])
def test_every_change_is_seen_and_only_what_changed_is_read(tmp_path, tree, change):
    before, _ = digest(tmp_path, tree)
    if change == "add":
        (tree / "a" / "new").write_text("new")
    elif change == "remove":
        (tree / "a" / "b").unlink()
    elif change == "rename":
        (tree / "a" / "b").rename(tree / "a" / "b2")
    elif change == "dir-to-file":
        for p in sorted((tree / "z").rglob("*"), reverse=True):
            p.unlink() if p.is_file() else p.rmdir()
        (tree / "z").rmdir()
        (tree / "z").write_text("z is a file now")
    elif change == "new-subdir":
        (tree / "empty" / "deeper" / "f").write_text("f")
    elif change == "touch":
        os.utime(tree / "a0")
    d, hashed = digest(tmp_path, tree)
    assert d == plain(tree)
    assert (d == before) == (change == "touch")
    expected = {"add": 3, "remove": 0, "rename": len("content of a/b"), "dir-to-file": len("z is a file now"),
                "new-subdir": 1, "touch": len("content of a0")}[change]
    assert hashed == expected  # unchanged files are never read again
    settle()
    assert digest(tmp_path, tree)[0] == d  # files that were too young are read once more, then trusted
    assert digest(tmp_path, tree) == (d, 0)


def test_a_dangling_symlink_that_comes_to_life_is_seen(tmp_path, tree):
    (tree / "a" / "link").symlink_to(tmp_path / "target")  # dangling: neither file nor directory
    settle()
    before, _ = digest(tmp_path, tree)
    assert digest(tmp_path, tree)[0] == before
    (tmp_path / "target").write_text("alive")  # the link's directory does not change
    d, _ = digest(tmp_path, tree)
    assert d != before and d == plain(tree)


def test_a_file_written_within_the_racy_window_is_read_again(tmp_path):
    root = tmp_path / "t"
    make_tree(root)
    c = fresh(tmp_path)
    c.path_digest(root)
    c.save()
    d, hashed = digest(tmp_path, root)  # not settled when first seen: not trusted
    assert d == plain(root) and hashed > 0


@pytest.mark.parametrize("garbage", [b"", b"\x00\x01junk", b"\xe9" * 100])
def test_a_damaged_tree_cache_is_discarded_with_one_warning(tmp_path, tree, garbage, capsys):
    from palmcast.engine import jsonio

    jsonio._warned.clear()
    (f,) = (tmp_path / "cache" / "trees").iterdir()
    f.write_bytes(garbage)
    d, _ = digest(tmp_path, tree)
    err = capsys.readouterr().err
    assert d == plain(tree)
    assert err.count("\n") == 1 and "damaged cache discarded" in err


@pytest.mark.parametrize("bad", ["short", "names", "parts", "json"])
def test_wrong_shaped_records_are_ignored(tmp_path, tree, bad, capsys):
    import marshal

    from palmcast.engine import jsonio

    jsonio._warned.clear()
    (f,) = (tmp_path / "cache" / "trees").iterdir()
    magic, version, root, table = marshal.loads(f.read_bytes())
    for k, (dsig, names, sigs, parts) in list(table.items()):
        table[k] = {"short": (1, 2), "names": (dsig, tuple(range(len(names))), sigs, parts),
                    "parts": (dsig, names, sigs, tuple(7 for _ in parts)),
                    "json": (None, names, b"\x00" * len(sigs), tuple(b"{not json" if isinstance(x, bytes) else x
                                                                    for x in parts))}[bad]
    f.write_bytes(marshal.dumps((magic, version, root, table)))
    assert digest(tmp_path, tree)[0] == plain(tree)
    assert "Traceback" not in capsys.readouterr().err


def test_the_per_file_cache_of_an_older_version_is_reused_then_emptied(tmp_path):
    root = tmp_path / "t"
    make_tree(root)
    settle()
    old = StatCache(tmp_path / "cache" / "statcache.json")
    want = plain(root)
    for rel, _size, _digest in old.tree(root):  # what the per-file cache held for a tree
        old.digest(os.path.join(root, rel))
    old.save()
    d, hashed = digest(tmp_path, root)
    assert d == want and hashed == 0  # nothing re-read on the first call of the new cache
    assert StatCache(tmp_path / "cache" / "statcache.json").entries == {}  # and the tree's entries moved out


def test_gc_prunes_tree_caches_of_roots_that_are_gone(tmp_path, tree):
    import shutil

    trees = tmp_path / "cache" / "trees"
    assert prune(trees) == 0 and len(list(trees.iterdir())) == 1
    shutil.rmtree(tree)
    assert prune(trees) == 1 and list(trees.iterdir()) == []


def test_a_directory_input_edited_in_place_makes_its_stage_stale_on_the_command_line(tmp_path):
    import json

    from engine_helpers import built, cli, run, write, write_spec

    root = tmp_path / "proj"
    write(root, "stages/read.py", "def run(ctx):\n    ctx.outputs['out'].write_text(str(sorted(p.name for p in ctx.inputs['d'].rglob('*'))))\n")
    make_tree(root / "data" / "tree")
    write_spec(root, {"profiles": {"smoke": {"params": {}}},
                      "stages": {"read": {"inputs": {"d": "data/tree"}, "outputs": ["out"]}}})
    settle()
    assert built(run(root)) == {"read"}
    settle()

    def state():
        code, out, err = cli(root, "status", "--json")
        assert code == 0, err
        return json.loads(out)["stages"]["read"]["state"]

    assert state() == "up-to-date" and state() == "up-to-date"  # the tree cache is written, then read
    f = root / "data" / "tree" / "a" / "c" / "d"
    st = f.stat()
    f.write_text(f.read_text().replace("content", "CONTENT"))
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert state() == "stale"
    assert built(run(root)) == {"read"}
