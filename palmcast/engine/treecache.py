"""Directory digests without re-reading, or re-serialising, an unchanged tree.

A directory's digest is BLAKE3 over the canonical JSON of ``[[relpath, size,
digest], ...]`` sorted by relpath (``hashing``). For a tree of 145,000 files that
JSON is 19 MB, and a per-file JSON stat cache of it is 30 MB to decode: most of
a warm ``status`` over a real download. This cache keeps, per tree root, one
record per directory::

    relpath of the directory -> (dsig, names, sigs, parts)

- ``dsig``: the directory's own (mtime_ns, ctime_ns, inode, device), or None;
- ``names``: its regular files (after following symlinks), sorted;
- ``sigs``: (size, mtime_ns, inode, ctime_ns) of each of ``names``, packed as int64;
- ``parts``: the directory's share of the canonical JSON in sorted order: bytes
  (the ``["rel",size,"digest"]`` items of a run of its files, comma-joined) and
  str (a subdirectory, whose own record follows the same rule).

**What is trusted, and what is not.** A directory's mtime and ctime change when
an entry is created, removed or renamed in it, and never when a file in it is
written: an in-place edit (even with its size and mtime restored by ``touch -r``)
changes only that file's ctime. So the directory's signature may stand for its
*listing* (which names exist; no ``scandir``), never for its files' *contents*:
every file is still ``stat``-ed on every call and compared with its recorded
size, mtime, inode and ctime, and a directory whose signatures all match reuses
its recorded JSON bytes (no per-file Python objects, no JSON encoding). A
directory holding anything but regular files and directories (a dangling
symlink, a socket) is always listed again: such an entry can become a file
without its directory changing. Records are only trusted when the directory's
and each file's timestamps were older than ``RACY_NS`` when they were taken.

The cache file (``.palmcast/trees/<digest of the root's path>.bin``) is
``marshal``-ed: loading it is a memory copy, where JSON took seconds. It is
written only by this engine; a damaged one is discarded with one warning.
"""

from __future__ import annotations

import marshal
import os
import stat as stat_mod
import time
from array import array
from pathlib import Path
from typing import Any

from palmcast.engine import statmany
from palmcast.engine.framed import frame, unframe

TREE_CACHE_MAGIC = "palmcast-tree"
TREE_CACHE_VERSION = 1
NEVER = (-1, -1, -1, -1)  # the signature of a file too young to trust: never matches a stat


class _Changed(Exception):
    """A recorded subdirectory is no longer a directory: list the tree again from its root."""


def _settled(*ns: int, racy_ns: int) -> bool:
    return time.time_ns() - max(ns) > racy_ns


def _valid_record(r: Any) -> bool:
    return (r.__class__ is tuple and len(r) == 4 and (r[0] is None or r[0].__class__ is tuple)
            and r[1].__class__ is tuple and r[2].__class__ is bytes and r[3].__class__ is tuple
            and len(r[2]) == 32 * len(r[1]) and all(x.__class__ is bytes or x.__class__ is str for x in r[3]))


class TreeDigests:
    """Digests of directory trees, one ``marshal`` file of per-directory records per root."""

    def __init__(self, cache_dir: Path | None, hash_file: Any, racy_ns: int, legacy: Any = None) -> None:
        self.cache_dir = cache_dir
        self.hash_file = hash_file
        self.racy_ns = racy_ns
        self.legacy = legacy  # path -> (sig, digest) | None: the per-file stat cache's entry, taken out of it
        self.hashed_bytes = 0
        self._dirty: dict[str, dict[str, tuple]] = {}  # root -> new table, to be saved
        self._sigs: dict[str, bytes | None] = {}  # directory -> its recorded files' signatures, taken up front

    def file_for(self, root: str) -> Path | None:
        if self.cache_dir is None:
            return None
        import blake3

        return self.cache_dir / f"{blake3.blake3(root.encode('utf-8', 'surrogateescape')).hexdigest()[:24]}.bin"

    def _load(self, root: str) -> dict[str, tuple]:
        from palmcast.engine.jsonio import read_marshal_cache

        data = read_marshal_cache(self.file_for(root), lambda d: (
            d.__class__ is tuple and len(d) == 4 and d[0] == TREE_CACHE_MAGIC and d[2] == root
            and d[3].__class__ is dict))
        return data[3] if data is not None and data[1] == TREE_CACHE_VERSION else {}

    def digest(self, root: Path) -> str:
        """BLAKE3 of the canonical JSON of ``[[relpath, size, digest], ...]`` under directory ``root``."""
        import blake3

        full = os.path.abspath(root)
        table = self._load(full)
        self._sigs = self._stat_recorded(full, table)
        new: dict[str, tuple] = {}
        chunks: list[bytes] = []
        try:
            self._walk(full, "", table, new, chunks, True)
        except _Changed:  # a recorded subdirectory became something else: list every directory again
            new, chunks = {}, []
            self._walk(full, "", table, new, chunks, False)
        except (ValueError, TypeError, AttributeError, KeyError, IndexError):
            # a record of the right outer shape holding wrong values: caches are disposable
            from palmcast.engine.jsonio import warn

            warn(self.file_for(full) or full, "damaged cache discarded; rebuilding it")
            new, chunks = {}, []
            self._walk(full, "", {}, new, chunks, False)
        self._sigs = {}
        if new != table:
            self._dirty[full] = new
        h = blake3.blake3()
        h.update(b"[")
        h.update(b",".join(chunks))
        h.update(b"]")
        return h.hexdigest()

    @staticmethod
    def _stat_recorded(full: str, table: dict[str, tuple]) -> dict[str, bytes | None]:
        """The signatures of the files of every directory whose listing the table may vouch for,
        in one batch (``statmany``: on several cores for a large tree)."""
        batch = []
        for rel, rec in table.items():
            if rel.__class__ is str and _valid_record(rec) and rec[0] is not None:
                batch.append((f"{full}/{rel[:-1]}" if rel else full, rec[1]))
        return {d: sig for (d, _), sig in zip(batch, statmany.many(batch), strict=True)}

    def _walk(self, full: str, rel: str, table: dict[str, tuple], new: dict[str, tuple], chunks: list[bytes],
              trust: bool) -> None:
        st = os.stat(full)
        if trust and not stat_mod.S_ISDIR(st.st_mode):
            raise _Changed(full)
        dsig = (st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev)
        rec = table.get(rel)
        if rec is not None and not _valid_record(rec):
            rec = None
        if trust and rec is not None and rec[0] == dsig:
            if self._sigs.pop(full, None) != rec[2]:
                rec = self._scan(full, rel, rec, dsig, st)
        else:
            rec = self._scan(full, rel, rec, dsig, st)
        new[rel] = rec
        for p in rec[3]:
            if p.__class__ is str:
                self._walk(f"{full}/{p}", f"{rel}{p}/", table, new, chunks, trust)
            else:
                chunks.append(p)

    def _scan(self, full: str, rel: str, old: tuple | None, dsig: tuple, dst: os.stat_result) -> tuple:
        """List ``full`` again; re-hash only the files whose signature differs from ``old``'s."""
        import json

        known: dict[str, tuple[tuple[int, ...], str]] = {}
        if old is not None:
            sigs = array("q")
            sigs.frombytes(old[2])
            digests = {}
            for p in old[3]:
                if p.__class__ is bytes:
                    for r, _size, d in json.loads(b"[" + p + b"]"):
                        digests[r] = d
            for i, n in enumerate(old[1]):
                d = digests.get(rel + n)
                if d is not None:
                    known[n] = (tuple(sigs[4 * i: 4 * i + 4]), d)
        files: list[tuple[str, os.stat_result]] = []
        dirs: list[str] = []
        plain = True  # only regular files and directories: the listing may be trusted next time
        with os.scandir(full) as it:
            for e in it:
                if e.is_dir():
                    dirs.append(e.name)
                elif e.is_file():
                    files.append((e.name, e.stat()))
                else:
                    plain = False
        files.sort(key=lambda t: t[0])
        items: list[tuple[str, list]] = []
        names: list[str] = []
        flat: list[int] = []
        for n, s in files:
            sig = (s.st_size, s.st_mtime_ns, s.st_ino, s.st_ctime_ns)
            k = known.get(n)
            if k is None and self.legacy is not None:  # first listing since per-file caching: reuse its entry
                k = self.legacy(f"{full}/{n}")
            if k is not None and k[0] == sig:
                d = k[1]
            else:
                d = self.hash_file(f"{full}/{n}", s.st_size)
                self.hashed_bytes += s.st_size
            names.append(n)
            flat.extend(sig if _settled(s.st_mtime_ns, s.st_ctime_ns, racy_ns=self.racy_ns) else NEVER)
            items.append((n, [rel + n, s.st_size, d]))
        items.extend((d + "/", None) for d in dirs)  # a subdirectory sorts as "name/" (its files' prefix)
        items.sort(key=lambda t: t[0])
        parts: list[Any] = []
        run: list[list] = []
        for key, item in items:
            if item is not None:
                run.append(item)
                continue
            if run:
                parts.append(json.dumps(run, ensure_ascii=False, separators=(",", ":"))[1:-1].encode())
                run = []
            parts.append(key[:-1])
        if run:
            parts.append(json.dumps(run, ensure_ascii=False, separators=(",", ":"))[1:-1].encode())
        trusted = plain and _settled(dst.st_mtime_ns, dst.st_ctime_ns, racy_ns=self.racy_ns)
        try:
            sig_bytes = array("q", flat).tobytes()
        except OverflowError:  # a value beyond int64 (an odd filesystem): keep the digests, trust nothing
            sig_bytes, trusted = array("q", [-1] * len(flat)).tobytes(), False
        return (dsig if trusted else None, tuple(names), sig_bytes, tuple(parts))

    def save(self) -> None:
        """Write back every table that changed (atomically); a failed write is a warning."""
        from palmcast.engine.jsonio import write_cache_bytes

        for root, table in self._dirty.items():
            path = self.file_for(root)
            if path is not None:
                write_cache_bytes(path, frame(marshal.dumps((TREE_CACHE_MAGIC, TREE_CACHE_VERSION, root, table))))
        self._dirty.clear()


def prune(cache_dir: Path) -> int:
    """Remove the tree caches whose root no longer exists (``gc``); returns how many."""
    n = 0
    try:
        files = list(os.scandir(cache_dir))
    except OSError:
        return 0
    for e in files:
        if not e.name.endswith(".bin"):
            continue
        try:
            with open(e.path, "rb") as f:
                payload = unframe(f.read())
            data = marshal.loads(payload) if payload is not None else None
            root = data[2] if data.__class__ is tuple and len(data) == 4 else None
        except (OSError, ValueError, EOFError, TypeError):
            root = None
        if root is None or not os.path.isdir(root):
            try:
                os.unlink(e.path)
                n += 1
            except OSError:
                pass
    return n
