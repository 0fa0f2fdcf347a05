"""Whether a stored artifact is exactly what its manifest lists (``Store.damage``).

An artifact is reused, called up to date or published only if:

- every file the manifest lists is a regular file (not a symlink, not a device or FIFO)
  of the recorded size;
- its bytes match the recorded digest, unless a passing check of this artifact
  (``checked.py``) vouches for the file's current signature: the same inode and ctime,
  and an mtime equal to the manifest's (no call sets a ctime back, so an edit with the
  size and mtime put back shows as another ctime);
- every directory of the artifact holds only the names the manifest lists (the outputs
  and ``manifest.json`` at the top, each output directory's files and subdirectories
  below).

The first check of a new artifact therefore reads every byte once (through the stat
cache when the caller passes its ``digest``); the checks after it pass on the signatures
alone: those of every file and of every directory (``.``), whose mtime and ctime change
when a name is added, removed or replaced.
"""

from __future__ import annotations

import os
import stat as _stat
from collections.abc import Callable
from typing import Any

Seen = list[tuple[str, tuple[str, ...], list[int]]]  # (dir, names, their flat signatures)


def _kind(mode: int) -> str:
    if _stat.S_ISLNK(mode):
        return "a symlink"
    if _stat.S_ISDIR(mode):
        return "a directory"
    if _stat.S_ISFIFO(mode):
        return "a FIFO"
    if _stat.S_ISSOCK(mode):
        return "a socket"
    if _stat.S_ISCHR(mode) or _stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def expected_names(m: dict[str, Any]) -> dict[str, set[str]]:
    """``dir (relative to the artifact) -> the names it must hold`` for manifest ``m``."""
    names: dict[str, set[str]] = {"": {"manifest.json"}}
    for name, o in m["outputs"].items():
        names[""].add(name)
        if o["type"] != "dir":
            continue
        names.setdefault(name, set())
        for rel in o["files"]:
            parts = rel.split("/")
            d = name
            for part in parts[:-1]:
                names.setdefault(d, set()).add(part)
                d = f"{d}/{part}"
                names.setdefault(d, set())
            names.setdefault(d, set()).add(parts[-1])
    return names


def check(base_s: str, m: dict[str, Any], before: dict[str, tuple[int, int]],
          digest: Callable[[str, os.stat_result], str] | None, seen: dict[str, tuple[list[str], list[int]]]) -> str | None:
    """Why the artifact at ``base_s`` with manifest ``m`` may not be reused (None: it may).

    ``before``: ``rel -> (inode, ctime_ns)`` as the last passing check saw each file; ``seen``
    collects, per directory, the names checked and their signatures, for ``checked.record``."""
    from palmcast.engine.hashing import hash_file

    mtimes = m.get("mtimes") if isinstance(m.get("mtimes"), dict) else {}
    for name, o in m["outputs"].items():
        files = {name: (o["size"], o["digest"])} if o["type"] == "file" else {
            f"{name}/{rel}": (v[0], v[1]) for rel, v in o["files"].items()}
        for rel, (size, want) in files.items():
            p = f"{base_s}/{rel}"  # rel is a relative POSIX path (the manifest's shape was checked)
            try:
                st = os.lstat(p)
            except OSError:
                return f"{p}: missing"
            if not _stat.S_ISREG(st.st_mode):
                return f"{p}: {_kind(st.st_mode)}, not the file the manifest lists"
            if st.st_size != size:
                return f"{p}: size differs from the manifest"
            vouched = before.get(rel) == (st.st_ino, st.st_ctime_ns) and mtimes.get(rel) in (None, st.st_mtime_ns)
            if not vouched and (digest(p, st) if digest else hash_file(p, st.st_size)) != want:
                return f"{p}: content differs from the manifest"
            d, _, n = rel.rpartition("/")
            names, sigs = seen.get(d) or seen.setdefault(d, ([], []))
            names.append(n)
            sigs.extend((st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns))
    for d, want_names in expected_names(m).items():
        full = f"{base_s}/{d}" if d else base_s
        try:
            dst = os.lstat(full)
            with os.scandir(full) as it:
                present = [e.name for e in it]
        except OSError:
            return f"{full}: missing"
        extra = sorted(set(present) - want_names)
        if extra:
            return f"{full}/{extra[0]}: not in the manifest"
        names, sigs = seen.get(d) or seen.setdefault(d, ([], []))
        names.append(".")  # the directory itself: a name added, removed or replaced changes its mtime and ctime
        sigs.extend((dst.st_size, dst.st_mtime_ns, dst.st_ino, dst.st_ctime_ns))
    return None
