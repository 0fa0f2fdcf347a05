"""Artifacts that passed the damage check, remembered by the signatures of their files.

``Store.damage`` compares each output file's size and mtime with the manifest before an
artifact is reused or called up to date: for the smoke study that is 29 manifests (3.5 MB
of JSON) and 10,700 files, most of a warm ``status``. Once an artifact has passed, this
cache keeps, per key, the (size, mtime_ns, inode, ctime_ns) of every file the check read,
the manifest included, grouped by directory: the signatures the check itself saw (each file's
taken before it was compared, the manifest's before it was read), so a change while the check
ran shows as another signature next time. The next check ``stat``-s the same files
(``statmany``, in one batch for all keys) and, if every signature is unchanged, the
artifact passes without its manifest being read: nothing the full check looks at can have
changed, since any write, ``chmod``, ``touch`` or replacement changes a file's ctime or
inode, and no call sets a ctime back. Anything else (a signature differs, a file is
missing, no entry) falls back to the full check. As everywhere in the engine, signatures
younger than ``RACY_NS`` are not kept.

``.palmcast/checked.bin`` is ``marshal``-ed, written only by this engine, and disposable:
a damaged one is discarded with one warning. Entries of artifacts no longer in the store
are dropped when it is saved.
"""

from __future__ import annotations

import marshal
import os
import time
from array import array
from pathlib import Path
from typing import Any

from palmcast.engine import statmany

MAGIC, VERSION = "palmcast-checked", 3  # 2: the manifest's metrics kept beside the signatures; 3: each directory (".")
Groups = list[tuple[str, tuple[str, ...]]]  # (directory relative to the artifact, file names)


def _valid(entry: Any) -> bool:
    return (entry.__class__ is tuple and len(entry) == 3 and entry[0].__class__ is tuple
            and entry[1].__class__ is tuple and len(entry[0]) == len(entry[1])
            and all(g.__class__ is tuple and len(g) == 2 and g[0].__class__ is str and g[1].__class__ is tuple
                    for g in entry[0])
            and all(s.__class__ is bytes for s in entry[1]) and entry[2].__class__ is dict)


def _dirs(store_base: str, key: str, entry: tuple) -> statmany.Batch:
    """The (directory, names) of ``key``'s remembered files, as ``statmany.many`` takes them."""
    base = f"{store_base}/{key[:2]}/{key}"
    return [(f"{base}/{d}" if d else base, names) for d, names in entry[0]]


class CheckedArtifacts:
    """``key -> (groups, signatures, metrics)`` of the artifacts that passed ``Store.damage``
    (the metrics are the manifest's, so a run record need not decode it either)."""

    def __init__(self, path: Path | None, racy_ns: int) -> None:
        self.path = path
        self.racy_ns = racy_ns
        self._table: dict[str, tuple] | None = None
        self._now: dict[str, list[bytes | None]] = {}  # key -> signatures taken by prefetch
        self._dirty = False
        self.passed: set[str] = set()  # keys that passed here by their signatures

    @property
    def table(self) -> dict[str, tuple]:
        if self._table is None:
            self._table = self._load()
        return self._table

    def _load(self) -> dict[str, tuple]:
        from palmcast.engine.jsonio import read_marshal_cache

        data = read_marshal_cache(self.path, lambda d: (
            d.__class__ is tuple and len(d) == 3 and d[0] == MAGIC and d[2].__class__ is dict))
        return data[2] if data is not None and data[1] == VERSION else {}

    def prefetch(self, store_base: str, keys: list[str]) -> None:
        """Take the signatures of every remembered file of ``keys`` in one batch (on several
        cores when it is large), for the ``passes`` calls that follow."""
        batch, spans = [], []
        for key in keys:
            e = self.table.get(key)
            if e is None or not _valid(e):
                continue
            spans.append((key, len(batch), len(e[0])))
            batch.extend(_dirs(store_base, key, e))
        sigs = statmany.many(batch)
        for key, start, n in spans:
            self._now[key] = sigs[start:start + n]

    def passes(self, store_base: str, key: str) -> bool:
        """Whether every file the last passing check of ``key`` read is unchanged since."""
        e = self.table.get(key)
        if e is None or not _valid(e):
            return False
        now = self._now.pop(key, None)
        if now is None:
            now = statmany.many(_dirs(store_base, key, e))
        if list(e[1]) != now:
            return False
        self.passed.add(key)
        return True

    def previous(self, key: str) -> dict[str, tuple[int, int]]:
        """``rel path -> (inode, ctime_ns)`` of each file of ``key`` as its last passing check saw it
        ({} without a valid entry): a file whose size and mtime still match the manifest but whose
        inode or ctime changed since was written (or replaced) with its mtime put back, and is hashed."""
        e = self.table.get(key)
        if e is None or not _valid(e):
            return {}
        out: dict[str, tuple[int, int]] = {}
        for (d, names), sig in zip(e[0], e[1], strict=True):
            q = array("q", sig)
            if len(q) != 4 * len(names):
                return {}
            for i, n in enumerate(names):
                out[f"{d}/{n}" if d else n] = (q[4 * i + 2], q[4 * i + 3])
        return out

    def metrics(self, key: str) -> dict[str, Any] | None:
        """The manifest's metrics of a key that passed here by its signatures (else None)."""
        return self.table[key][2] if key in self.passed else None

    def record(self, key: str, seen: list[tuple[str, tuple[str, ...], list[int]]], metrics: dict[str, Any]) -> None:
        """Remember ``key`` as passed: per directory, its checked files and the (size, mtime_ns,
        inode, ctime_ns) each had *when it was checked* (flat); nothing if one is racy."""
        newest = time.time_ns() - self.racy_ns
        groups, sigs = [], []
        for d, names, flat in seen:
            if any(flat[i] > newest or flat[i + 2] > newest for i in range(1, len(flat), 4)):  # mtime, ctime
                return
            try:
                sigs.append(array("q", flat).tobytes())
            except OverflowError:  # a value beyond int64 (an odd filesystem): keep no entry
                return
            groups.append((d, names))
        try:
            marshal.dumps(metrics)
        except ValueError:  # not plain data: keep no entry rather than a partial one
            return
        self.table[key] = (tuple(groups), tuple(sigs), metrics)
        self._dirty = True

    def save(self, store_base: str) -> None:
        """Write the table back if it changed, without the keys no longer in the store."""
        from palmcast.engine.framed import frame
        from palmcast.engine.jsonio import write_cache_bytes

        if not self._dirty or self.path is None:
            return
        table = {k: v for k, v in self.table.items() if os.path.isdir(f"{store_base}/{k[:2]}/{k}")}
        write_cache_bytes(self.path, frame(marshal.dumps((MAGIC, VERSION, table))))
        self._dirty = False
