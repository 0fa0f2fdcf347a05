"""Whole code closures remembered across commands (palmcast.engine.closurecache).

Each "command" is a fresh CodeAnalyser over the same cache directory, as two palmcast
processes would be. A remembered closure must equal the one followed from scratch after
any change to the files or to what a lookup would find.
"""

from __future__ import annotations

import json
import os
import shutil
import time

import pytest
from engine_helpers import write

from palmcast.engine import jsonio
from palmcast.engine.codehash import CodeAnalyser


def settle():
    time.sleep(0.15)  # past the racy window (mtime and ctime), as between a user's edits and commands


def project(tmp_path):
    root = tmp_path / "p"
    write(root, "stages/s.py", "import lib.helper\nimport helpers\nimport nspkg.sub.mod\nimport numpy\n")
    write(root, "lib/__init__.py", "")
    write(root, "lib/helper.py", "from .deep import x\n")
    write(root, "lib/deep.py", "x = 1\n")
    write(root, "nspkg/sub/mod.py", "y = 2\n")  # a namespace package: no __init__.py anywhere
    (root / ".palmcast").mkdir()  # as after a project's first command (creating it changes the root's mtime)
    settle()
    return root


def command(root):
    """A closure as a new command computes it, and whether it came from the closure cache."""
    a = CodeAnalyser(root, root / ".palmcast" / "codecache.json")
    followed = []
    real = a._file_info
    a._file_info = lambda *args: followed.append(args[0]) or real(*args)  # called only when following
    c = a.closure("stages/s.py")
    a.save()
    return c, not followed


def scratch(root):
    c = CodeAnalyser(root, None).closure("stages/s.py")
    return c.files, c.third_party, c.dynamic


def same(c, root):
    assert (c.files, c.third_party, c.dynamic) == scratch(root)


def test_a_settled_closure_is_reused_by_the_next_command(tmp_path):
    root = project(tmp_path)
    c1, hit1 = command(root)
    c2, hit2 = command(root)
    assert (hit1, hit2) == (False, True)
    assert set(c2.files) == {"stages/s.py", "lib/__init__.py", "lib/helper.py", "lib/deep.py", "nspkg/sub/mod.py"}
    assert c2.third_party == {"helpers", "numpy"}
    same(c2, root)


@pytest.mark.parametrize("change", [
    "edit a file in the closure",
    "same-size edit, mtime restored",
    "a project module now shadows a third-party name",
    "a namespace package gains an __init__.py",
    "a module becomes a package",
    "a file of the closure is removed",
    "a new import in a helper",
])
def test_every_change_is_followed_again(tmp_path, change):
    root = project(tmp_path)
    command(root)
    assert command(root)[1]
    if change == "edit a file in the closure":
        write(root, "lib/deep.py", "x = 3\nimport yaml\n")
    elif change == "same-size edit, mtime restored":
        p = root / "lib" / "deep.py"
        st = p.stat()
        p.write_text("x = 9\n")
        os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
    elif change == "a project module now shadows a third-party name":
        write(root, "helpers.py", "z = 1\n")
    elif change == "a namespace package gains an __init__.py":
        write(root, "nspkg/sub/__init__.py", "import json\nw = 0\n")
    elif change == "a module becomes a package":
        (root / "lib" / "deep.py").unlink()
        write(root, "lib/deep/__init__.py", "x = 2\n")
    elif change == "a file of the closure is removed":
        (root / "nspkg" / "sub" / "mod.py").unlink()
    elif change == "a new import in a helper":
        write(root, "lib/helper.py", "from .deep import x\nimport lib.extra\n")
        write(root, "lib/extra.py", "e = 1\n")
    settle()
    c, hit = command(root)
    assert not hit
    same(c, root)
    c, hit = command(root)  # and the new closure is remembered in its turn
    assert hit
    same(c, root)


def test_a_change_inside_the_racy_window_is_not_remembered(tmp_path):
    root = project(tmp_path)
    write(root, "lib/deep.py", "x = 4\n")  # no settle: the edit is younger than the window
    assert not command(root)[1]
    assert not command(root)[1]  # the fresh signature was not kept
    settle()
    command(root)
    assert command(root)[1]


def test_a_damaged_cache_is_discarded_with_one_warning(tmp_path, capsys):
    root = project(tmp_path)
    command(root)
    path = root / ".palmcast" / "closures.json"
    data = json.loads(path.read_text())
    (entry,) = data["closures"].values()
    entry["files"][0][1] = 3  # a digest that is no string, its file's signature still holding
    path.write_text(json.dumps(data))
    c, hit = command(root)
    assert not hit
    same(c, root)
    assert capsys.readouterr().err.count("damaged cache entry discarded") == 1
    path.write_text("[1, 2]")
    jsonio._warned.clear()  # one warning per file and process: this test plays two processes
    c, hit = command(root)
    assert not hit
    assert "damaged cache discarded" in capsys.readouterr().err
    assert command(root)[1]


def test_a_copied_project_follows_its_own_files(tmp_path):
    """The cache travels with a copied `.palmcast/`: the copy's new inodes are not the recorded ones."""
    root = project(tmp_path)
    command(root)
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    write(copy, "lib/deep.py", "x = 5\n")
    settle()
    c, hit = command(copy)
    assert not hit
    assert c.files["lib/deep.py"] == scratch(copy)[0]["lib/deep.py"] != scratch(root)[0]["lib/deep.py"]
