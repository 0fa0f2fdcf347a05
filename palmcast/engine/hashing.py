"""Content digests (BLAKE3) and the stat cache that avoids re-hashing.

- A file's digest is BLAKE3 over its bytes; large files are hashed through
  ``update_mmap`` with BLAKE3's own threads (about 10 GB/s from page cache).
- A directory's digest is BLAKE3 over the canonical JSON of
  ``[[relpath, size, digest], ...]`` sorted by POSIX relative path, so it
  depends on names and contents only (not on mtimes, owners or walk order).
- The stat cache maps ``path -> (size, mtime_ns, inode, ctime_ns, digest)``; a
  file whose stat matches is not read again. Files inside a directory input are
  kept per directory instead (``treecache``), so a warm tree of 145,000 files is
  one ``stat`` per file and no JSON. The ctime is what catches an edit
  whose size and mtime were restored (``cp -p``, ``touch -r``): no user call can
  set it back. A touched but unchanged file is re-hashed
  once, gets the same digest, and so never causes a rerun. Entries whose mtime
  or ctime is too close to "now" are not cached (a later write within the same
  timestamp tick could otherwise go unseen; git calls this "racy").
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import blake3

from palmcast.engine.jsonio import read_cache, warn, write_cache

MMAP_THRESHOLD = 4 << 20  # bytes; below this, one read() is cheaper than mmap
RACY_NS = 100_000_000  # 0.1 s: entries younger than this are not cached
STAT_CACHE_VERSION = 2  # 2: ctime_ns added


def stat_sig(st: os.stat_result) -> tuple[int, int, int, int]:
    """What the caches compare: (size, mtime_ns, inode, ctime_ns)."""
    return (st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns)


def settled(st: os.stat_result) -> bool:
    """Whether a file's stat is old enough to be cached (not "racy"): its mtime *and* its ctime.

    ``touch -r`` sets the mtime back but leaves the ctime at "now": a second same-size edit
    within the same timestamp tick, its mtime restored too, would leave every field as the
    cache recorded it, so a file changed that recently is not cached yet."""
    return time.time_ns() - max(st.st_mtime_ns, st.st_ctime_ns) > RACY_NS


def _valid_entry(e: Any) -> bool:
    return isinstance(e, list) and len(e) == 5 and all(isinstance(x, int) for x in e[:4]) and isinstance(e[4], str)


def canonical_json(obj: Any) -> bytes:
    """Canonical JSON: sorted keys, no whitespace, UTF-8 (the key's preimage)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False).encode()


def digest_bytes(data: bytes) -> str:
    """Hex BLAKE3 digest of ``data``."""
    return blake3.blake3(data).hexdigest()


def digest_json(obj: Any) -> str:
    """Hex BLAKE3 digest of the canonical JSON of ``obj``."""
    return digest_bytes(canonical_json(obj))


_global_pool_pid: int | None = None  # the process in which BLAKE3's global thread pool was started


def _max_threads() -> int:
    """BLAKE3's threads for a large file. Its global (rayon) pool does not survive a fork: a forked
    worker that used it would wait forever for threads that live only in the runner (a sweep whose
    first point published large files hung its next point's workers). So only the process that
    started the global pool uses it; a forked child hashes with a pool of its own."""
    global _global_pool_pid
    pid = os.getpid()
    if _global_pool_pid is None:
        _global_pool_pid = pid
    return blake3.blake3.AUTO if _global_pool_pid == pid else (os.cpu_count() or 1)


def hash_file(path: str | os.PathLike[str], size: int | None = None) -> str:
    """Hex BLAKE3 digest of one file's bytes."""
    if size is None:
        size = os.stat(path).st_size
    if size >= MMAP_THRESHOLD:
        h = blake3.blake3(max_threads=_max_threads())
        h.update_mmap(os.fspath(path))
        return h.hexdigest()
    with open(path, "rb") as f:
        return blake3.blake3(f.read()).hexdigest()


def walk_files(root: Path, follow_links: bool = True) -> list[tuple[str, os.stat_result]]:
    """All regular files under ``root`` as ``(posix relpath, stat)``, sorted by relpath."""
    out: list[tuple[str, os.stat_result]] = []
    stack = [("", os.fspath(root))]
    while stack:
        rel, full = stack.pop()
        with os.scandir(full) as it:
            for e in it:
                r = f"{rel}{e.name}"
                if e.is_dir(follow_symlinks=follow_links):
                    stack.append((r + "/", e.path))
                elif e.is_file(follow_symlinks=follow_links):
                    out.append((r, e.stat(follow_symlinks=follow_links)))
    out.sort(key=lambda t: t[0])
    return out


class StatCache:
    """Persistent ``path -> (size, mtime_ns, inode, ctime_ns, digest)`` map (JSON file)."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._entries: dict[str, list[Any]] | None = None
        self.dirty = False
        self._hashed_files = 0
        self._trees: Any = None  # treecache.TreeDigests, made on the first directory

    @property
    def hashed_bytes(self) -> int:
        """Bytes read to hash files (single files and files inside trees) by this cache."""
        return self._hashed_files + (self._trees.hashed_bytes if self._trees is not None else 0)

    @property
    def trees(self) -> Any:
        """The per-directory cache of tree digests (``palmcast/engine/treecache.py``), beside this file."""
        if self._trees is None:
            from palmcast.engine.treecache import TreeDigests

            self._trees = TreeDigests(self.path.parent / "trees" if self.path is not None else None, hash_file, RACY_NS,
                                      self._take)
        return self._trees

    def _take(self, path: str) -> tuple[tuple[int, ...], str] | None:
        """Remove ``path``'s entry and return ``(sig, digest)`` (a file now kept by the tree cache)."""
        e = self.entries.pop(path, None)
        if e is None:
            return None
        self.dirty = True
        return (tuple(e[:4]), e[4]) if _valid_entry(e) else None

    @property
    def entries(self) -> dict[str, list[Any]]:
        if self._entries is None:
            # a missing, old or damaged cache only costs re-hashing
            # entries are checked where they are used (_hit): validating 10,000 up front costs more
            data = read_cache(self.path, lambda d: isinstance(d, dict) and (d.get("v") != STAT_CACHE_VERSION
                              or isinstance(d["entries"], dict)))
            self._entries = data["entries"] if isinstance(data, dict) and data.get("v") == STAT_CACHE_VERSION else {}
        return self._entries

    def digest(self, path: str, st: os.stat_result | None = None) -> str:
        """Digest of file ``path`` (absolute), re-hashing only when its stat changed."""
        if st is None:
            st = os.stat(path)
        e = self._hit(path, st)
        if e is not None:
            return e
        d = hash_file(path, st.st_size)
        self._hashed_files += st.st_size
        if settled(st):
            self.entries[path] = [*stat_sig(st), d]
            self.dirty = True
        return d

    def _hit(self, path: str, st: os.stat_result) -> str | None:
        """The cached digest of ``path`` if its entry matches ``st``."""
        e = self.entries.get(path)
        if e is None:
            return None
        if not _valid_entry(e):
            warn(self.path or path, "damaged cache entry discarded; re-hashing")
            return None
        if e[0] == st.st_size and e[1] == st.st_mtime_ns and e[2] == st.st_ino and e[3] == st.st_ctime_ns:
            return e[4]
        return None

    def tree(self, root: Path) -> list[list[Any]]:
        """``[[relpath, size, digest], ...]`` for every file under directory ``root``, sorted by relpath.

        One pass of ``scandir`` with the cache lookup inline: a warm tree of
        10,000 files costs one ``stat`` per file and no reads.
        """
        entries = self.entries
        out: list[list[Any]] = []
        stack = [("", os.fspath(root))]
        while stack:
            rel, full = stack.pop()
            with os.scandir(full) as it:
                for e in it:
                    if e.is_dir():
                        stack.append((f"{rel}{e.name}/", e.path))
                        continue
                    if not e.is_file():
                        continue
                    st = e.stat()
                    c = entries.get(e.path)
                    if (c.__class__ is list and len(c) == 5 and c[0] == st.st_size and c[1] == st.st_mtime_ns
                            and c[2] == st.st_ino and c[3] == st.st_ctime_ns and c[4].__class__ is str):
                        out.append([rel + e.name, st.st_size, c[4]])
                    else:
                        out.append([rel + e.name, st.st_size, self.digest(e.path, st)])
        out.sort(key=lambda t: t[0])
        return out

    def path_digest(self, p: Path) -> str:
        """Digest of a file, or of a directory tree (see module docstring): ``digest_json(self.tree(p))``,
        computed from per-directory records that skip re-encoding unchanged directories."""
        if p.is_dir():
            return self.trees.digest(p)
        return self.digest(os.fspath(p))

    def save(self) -> None:
        """Write the caches back (atomically) if anything was added; a failed write is a warning."""
        if self._trees is not None:
            self._trees.save()
        if not self.dirty or self.path is None:
            return
        write_cache(self.path, {"v": STAT_CACHE_VERSION, "entries": self.entries})
        self.dirty = False
