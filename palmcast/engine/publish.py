"""Publish a stage output into the work tree (``publish: reports/{profile}``).

The destination is replaced atomically: the output is copied next to it,
then swapped in with renames, so readers see the old or the new tree, never a
mix. The copy is skipped when the destination already holds the same bytes
(checked through the stat cache), so a no-op run touches nothing.
"""

from __future__ import annotations

import os
from pathlib import Path

from palmcast.engine.hashing import StatCache
from palmcast.engine.store import rmtree


def link_problem(root: Path, dest: str) -> str | None:
    """Why publishing to ``dest`` (relative to ``root``) would write through a link: the first
    component from the root down, the destination included, that is a symlink (inside the
    project or out: ``reports -> .`` would replace pipeline.yaml), or that exists but is not a
    directory; None when every existing component is a plain directory."""
    import stat

    cur = root
    parts = Path(dest).parts
    for i, part in enumerate(parts):
        cur = cur / part
        try:
            st = os.lstat(cur)
        except FileNotFoundError:
            return None  # publish creates the rest
        except OSError as e:
            return f"{cur}: {e.strerror}"
        if stat.S_ISLNK(st.st_mode):
            return f"{cur} is a symlink (to {os.readlink(cur)}); publish never writes through links, remove it"
        if i < len(parts) - 1 and not stat.S_ISDIR(st.st_mode):
            return f"{cur} is not a directory"
    return None


def publish_output(src: Path, dest: Path, stat: StatCache) -> bool:
    """Copy ``src`` (file or directory) to ``dest``; return whether anything was written."""
    if dest.exists() and src.is_dir() == dest.is_dir():
        if stat.path_digest(dest) == stat.path_digest(src):
            return False
    import shutil  # only when copying: a no-op run finds the destination up to date

    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.{os.urandom(4).hex()}.tmp")
    try:
        if src.is_dir():
            shutil.copytree(src, tmp, copy_function=shutil.copyfile)
        else:
            shutil.copyfile(src, tmp)
    except BaseException as e:  # disk full mid-copy: leave the old destination and no partial copy
        _remove(tmp)
        if isinstance(e, shutil.Error) and e.args and isinstance(e.args[0], list) and e.args[0]:
            _src, dst, why = e.args[0][0]  # copytree gathers its errors into a list of (src, dst, why)
            raise OSError(None, str(why), dst) from None
        if isinstance(e, OSError):
            from palmcast.engine.atomic import named

            raise named(e, dest) from None
        raise
    if os.path.lexists(dest):
        old = dest.with_name(f".{dest.name}.{os.urandom(4).hex()}.old")
        os.rename(dest, old)
        os.rename(tmp, dest)
        _remove(old)
    else:
        os.rename(tmp, dest)
    return True


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        rmtree(p)
    elif os.path.lexists(p):
        os.unlink(p)
