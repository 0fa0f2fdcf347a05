"""Whole code closures remembered across commands (``.palmcast/closures.json``).

A closure (`codehash.CodeAnalyser.closure`) depends on two things: the bytes of the files in
it, and the answers to the existence questions asked while following imports (is there a
``numpy.py`` under the project root? a ``palmcast/engine/__init__.py``?). The per-file cache
already keys the first by each file's signature; this cache keeps the whole answer, with
the evidence for both:

- each file of the closure with its (size, mtime_ns, inode, ctime_ns), as stat-ed before it
  was read;
- each directory in which a name was looked up, with its (mtime_ns, ctime_ns, inode) as
  stat-ed before the first lookup in it, or "absent".

Creating, removing or renaming a name in a directory changes that directory's mtime and
ctime, so if every directory signature is unchanged, every lookup answers as it did; if
every file signature is unchanged too, the closure is the one recorded. Anything else (or
a signature younger than the stat cache's racy window) means the closure is followed again.
A warm ``status`` then costs one ``stat`` per file and directory instead of the lookups of
every import of every file.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

from palmcast.engine.jsonio import read_cache, warn, write_cache

VERSION = 1
KEEP = 256  # closures kept; those not used by the command that saves are dropped first

FileSig = tuple[int, int, int, int]  # size, mtime_ns, inode, ctime_ns
DirSig = tuple[int, int, int] | None  # mtime_ns, ctime_ns, inode; None: absent (or not a directory)


def file_sig(st: os.stat_result) -> FileSig:
    return (st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns)


def dir_sig(path: str) -> DirSig:
    try:
        st = os.stat(path)
    except OSError:
        return None
    if not stat.S_ISDIR(st.st_mode):
        return None
    return (st.st_mtime_ns, st.st_ctime_ns, st.st_ino)


class ClosureCache:
    """Closures by (entry file, extra modules), each with the signatures that vouch for it."""

    def __init__(self, root: Path, path: Path | None) -> None:
        self.root = os.fspath(root)
        self.path = path
        self._entries: dict[str, Any] | None = None
        self._used: set[str] = set()
        self._dirty = False
        # this command's signatures, shared by all closures: a file's as stat-ed before it was read
        # (note_read), else when a remembered closure was checked; a directory's before its first lookup
        self._file_sigs: dict[str, FileSig | None] = {}
        self._dir_sigs: dict[str, DirSig] = {}

    @staticmethod
    def key(entry_rel: str, extra_modules: list[str] | tuple[str, ...]) -> str:
        return entry_rel + "\0" + ",".join(extra_modules)

    @property
    def entries(self) -> dict[str, Any]:
        if self._entries is None:
            data = read_cache(self.path, lambda d: isinstance(d, dict) and (
                d.get("v") != VERSION or isinstance(d.get("closures"), dict)))
            self._entries = dict(data["closures"]) if isinstance(data, dict) and data.get("v") == VERSION else {}
        return self._entries

    def _file_now(self, rel: str) -> FileSig | None:
        if rel not in self._file_sigs:
            try:
                self._file_sigs[rel] = file_sig(os.stat(os.path.join(self.root, rel)))
            except OSError:
                self._file_sigs[rel] = None
        return self._file_sigs[rel]

    def note_read(self, rel: str, st: os.stat_result) -> None:
        """The signature of a file as stat-ed just before its source was read (the evidence ``put`` keeps)."""
        self._file_sigs[rel] = file_sig(st)

    def dir_now(self, rel: str) -> DirSig:
        if rel not in self._dir_sigs:
            self._dir_sigs[rel] = dir_sig(os.path.join(self.root, rel) if rel else self.root)
        return self._dir_sigs[rel]

    def note_lookup(self, rel_dir: str) -> None:
        """Take the evidence for a lookup in ``rel_dir`` before it is made: the directory's
        signature or, where it is absent, its nearest existing ancestor's (while that is
        unchanged the directory stays absent, so nothing below it can appear)."""
        d = rel_dir
        while self.dir_now(d) is None and d:
            d = os.path.dirname(d)

    def get(self, key: str) -> tuple[dict[str, str], list[str], list[str]] | None:
        """(files → digest, third-party names, dynamic sites) if every signature still holds."""
        e = self.entries.get(key)
        if e is None:
            return None
        # {"files": [[rel, digest, size, mtime, ino, ctime]], "dirs": [[rel] | [rel, mtime, ctime, ino]],
        #  "third_party": [name], "dynamic": [site]}; the shape is checked as it is read
        try:
            for d in e["dirs"]:
                if self.dir_now(d[0]) != (tuple(d[1:]) or None):
                    return None
            for rel, digest, *sig in e["files"]:
                if digest.__class__ is not str:
                    raise TypeError
                if self._file_now(rel) != tuple(sig):
                    return None
            third_party, dynamic = e["third_party"], e["dynamic"]
            ok = all(x.__class__ is str for x in third_party) and all(x.__class__ is str for x in dynamic)
        except (TypeError, ValueError, KeyError, IndexError, AttributeError):
            ok = False
        if not ok:
            warn(self.path or "closures", "damaged cache entry discarded; following the imports again")
            del self.entries[key]
            self._dirty = True
            return None
        self._used.add(key)
        return {f[0]: f[1] for f in e["files"]}, list(third_party), list(dynamic)

    def put(self, key: str, files: dict[str, str], third_party: set[str], dynamic: list[str], settled_ns: int) -> None:
        """Remember a closure just followed, with its files' signatures (``note_read``) and those of
        every existing directory this command looked in so far (a superset of what this closure
        consulted: more evidence than needed only costs a ``stat`` each). Nothing is kept if any
        signature changed within the last ``settled_ns`` (a later change in the same timestamp tick
        could go unseen)."""
        import time

        now = time.time_ns()
        file_sigs = self._file_sigs
        dir_sigs = {d: s for d, s in self._dir_sigs.items() if s is not None}
        fresh = [file_sigs.get(rel) for rel in files]
        if any(s is None or now - max(s[1], s[3]) <= settled_ns for s in fresh):
            return
        if any(s is not None and now - max(s[0], s[1]) <= settled_ns for s in dir_sigs.values()):
            return
        self.entries[key] = {
            "files": [[rel, files[rel], *file_sigs[rel]] for rel in sorted(files)],
            "dirs": [[d, *(s or ())] for d, s in sorted(dir_sigs.items())],
            "third_party": sorted(third_party),
            "dynamic": list(dynamic),
        }
        self._used.add(key)
        self._dirty = True

    def save(self) -> None:
        if not self._dirty or self.path is None:
            return
        entries = self.entries
        if len(entries) > KEEP:  # drop what this command did not use, then the oldest
            keep = [k for k in entries if k in self._used][-KEEP:]
            entries = {k: entries[k] for k in keep}
        write_cache(self.path, {"v": VERSION, "closures": entries})
        self._dirty = False
