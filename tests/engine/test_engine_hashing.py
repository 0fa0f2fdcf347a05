"""Unit tests: digests, the stat cache, and static import analysis."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import blake3
import pytest
from engine_helpers import write

from palmcast.engine.codehash import CodeAnalyser, analyse_source
from palmcast.engine.errors import CodeAnalysisError
from palmcast.engine.hashing import (
    MMAP_THRESHOLD,
    StatCache,
    canonical_json,
    digest_json,
    hash_file,
)


def old(p):
    t = time.time_ns() - 5_000_000_000
    os.utime(p, ns=(t, t))
    time.sleep(0.15)  # the ctime cannot be set back: wait until it is past the racy window too


def test_file_digest_is_blake3_small_and_mmap(tmp_path):
    small = tmp_path / "s"
    small.write_bytes(b"abc")
    big = tmp_path / "b"
    big.write_bytes(os.urandom(MMAP_THRESHOLD + 123))
    assert hash_file(small) == blake3.blake3(b"abc").hexdigest()
    assert hash_file(big) == blake3.blake3(big.read_bytes()).hexdigest()


FORK_AFTER_HASH = """
import os, sys
from palmcast.engine.hashing import hash_file
path = sys.argv[1]
want = hash_file(path)  # starts BLAKE3's global thread pool in this process
pid = os.fork()
if pid == 0:
    os._exit(0 if hash_file(path) == want else 3)
sys.exit(os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]))  # a child that hangs: the test's timeout
"""


@pytest.mark.timeout(120)  # a hang guard: a child waiting on its parent's BLAKE3 threads never ends
def test_a_forked_child_hashes_large_files_after_its_parent_did(tmp_path):
    # a pool worker is forked from a runner that may have hashed large files already
    big = tmp_path / "b"
    big.write_bytes(os.urandom(4 * MMAP_THRESHOLD))
    proc = subprocess.Popen([sys.executable, "-c", FORK_AFTER_HASH, str(big)], stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])})
    try:
        err = proc.communicate()[1]
    finally:  # the test's timeout (a hung child) ends here too: leave no process behind
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
    assert proc.returncode == 0, err


def test_canonical_json_ignores_key_order():
    assert canonical_json({"b": 1, "a": [1, {"y": 2, "x": 1}]}) == b'{"a":[1,{"x":1,"y":2}],"b":1}'
    assert digest_json({"a": 1, "b": 2}) == digest_json({"b": 2, "a": 1})


def test_stat_cache_skips_unchanged_and_rehashes_touched(tmp_path):
    f = tmp_path / "x"
    f.write_bytes(b"hello" * 1000)
    old(f)
    cache = StatCache(tmp_path / "cache.json")
    d1 = cache.digest(str(f))
    cache.save()
    c2 = StatCache(tmp_path / "cache.json")
    assert c2.digest(str(f)) == d1 and c2.hashed_bytes == 0
    os.utime(f)  # touched: re-hashed once, same digest
    c3 = StatCache(tmp_path / "cache.json")
    assert c3.digest(str(f)) == d1 and c3.hashed_bytes == 5000


def test_a_damaged_stat_cache_entry_is_rehashed_with_one_warning(tmp_path, capfd):
    import json

    from palmcast.engine.hashing import STAT_CACHE_VERSION

    f = tmp_path / "x"
    f.write_bytes(b"hello")
    cache = tmp_path / "cache.json"
    cache.write_text(json.dumps({"v": STAT_CACHE_VERSION, "entries": {str(f): ["not", "an", "entry"]}}))
    c = StatCache(cache)
    assert c.digest(str(f)) == hash_file(str(f)) and c.hashed_bytes == 5
    err = capfd.readouterr().err
    assert err.count("palmcast: warning:") == 1 and f"{cache}: damaged cache entry discarded; re-hashing" in err


def test_a_fresh_ctime_is_racy_even_with_an_old_mtime(tmp_path):
    # `touch -r` right after an edit: the mtime is old, the ctime is now; a second edit in the
    # same tick would leave size, mtime, inode and ctime as cached, so nothing is cached yet
    f = tmp_path / "x"
    f.write_bytes(b"one")
    t = time.time_ns() - 5_000_000_000
    os.utime(f, ns=(t, t))
    cache = StatCache(None)
    cache.digest(str(f))
    assert str(f) not in cache.entries


def test_racy_entries_are_not_cached(tmp_path):
    f = tmp_path / "x"
    f.write_bytes(b"new")
    cache = StatCache(None)
    cache.digest(str(f))
    assert str(f) not in cache.entries


def test_tree_digest_depends_on_names_and_contents_only(tmp_path):
    for root in (tmp_path / "a", tmp_path / "b"):
        write(root, "x/1.txt", "one")
        write(root, "2.txt", "two")
    os.utime(tmp_path / "b" / "2.txt", ns=(1, 1))
    c = StatCache(None)
    assert c.path_digest(tmp_path / "a") == c.path_digest(tmp_path / "b")
    (tmp_path / "b" / "2.txt").rename(tmp_path / "b" / "3.txt")
    assert c.path_digest(tmp_path / "a") != c.path_digest(tmp_path / "b")


def test_ast_digest_ignores_comments_formatting_docstrings():
    a = b'"""Doc."""\nimport os\n\ndef f(x):\n    "doc"\n    return x + 1  # c\n'
    b = b'import os\ndef f(x):\n    return (x +\n            1)\n'
    c = b'import os\ndef f(x):\n    return x + 2\n'
    da, db, dc = (analyse_source(s, "m.py", "m", False)[0] for s in (a, b, c))
    assert da == db != dc


def test_relative_and_nested_imports_are_found():
    src = b"from . import sib\nfrom ..up import thing\nimport json\n\ndef f():\n    import numpy.linalg\n"
    _, imports, dynamic = analyse_source(src, "pkg/sub/m.py", "pkg.sub.m", False)
    assert {"pkg.sub.sib", "pkg.up", "pkg.up.thing", "json", "numpy.linalg"} <= set(imports)
    assert dynamic == []


def test_dynamic_import_sites_are_reported():
    src = b"import importlib\nm = importlib.import_module(n)\ny = __import__(n)\nz = __import__('zz')\n"
    _, imports, dynamic = analyse_source(src, "a.py", "a", False)
    assert dynamic == ["a.py:2: import_module()", "a.py:3: __import__()"]
    assert "zz" in imports  # a literal name is a plain import


def test_closure_follows_project_modules_and_names_third_party(tmp_path):
    write(tmp_path, "stages/s.py", "from lib import helper\nimport numpy\n")
    write(tmp_path, "lib/__init__.py", "")
    write(tmp_path, "lib/helper.py", "from .deep import x\nimport yaml\n")
    write(tmp_path, "lib/deep.py", "x = 1\nimport os\n")
    c = CodeAnalyser(tmp_path, None).closure("stages/s.py")
    assert set(c.files) == {"stages/s.py", "lib/__init__.py", "lib/helper.py", "lib/deep.py"}
    assert c.third_party == {"numpy", "yaml"}


def test_syntax_error_names_file_and_line():
    with pytest.raises(CodeAnalysisError, match=r"bad.py:2: syntax error"):
        analyse_source(b"x = 1\ndef (:\n", "bad.py", "bad", False)


def test_package_index_keeps_a_map_per_sys_path(tmp_path, monkeypatch):
    """`palmcast` and `python -m palmcast.engine` see different sys.path: alternating must not rebuild."""
    import importlib.metadata as md
    import sys

    from palmcast.engine.codehash import PackageIndex

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    cache = tmp_path / "packages.json"
    base = list(sys.path)
    built = []
    real = md.packages_distributions
    monkeypatch.setattr(md, "packages_distributions", lambda: built.append(1) or real())
    for first in (a, b, a, b):
        monkeypatch.setattr(sys, "path", [str(first), *base])
        assert "numpy" in PackageIndex(cache, set()).map
    assert len(built) == 2  # one build per distinct path, then both reused
    (a / "new.dist-info").mkdir()  # an install into a path directory changes its mtime
    monkeypatch.setattr(sys, "path", [str(a), *base])
    assert "numpy" in PackageIndex(cache, set()).map
    assert len(built) == 3
