"""Checks that what a build read and what a run publishes are what the store recorded.

- ``InputSnapshot``: the stat of every file a build was given, taken before the
  stage runs and compared after it. Read-only bits do not stop a stage running
  as root; this does: a stage that changed an input fails, naming it. A change
  of size, mtime or inode (or a file added or removed) is a modification; a
  change of ctime alone (chmod, a hard link) is one only if the bytes differ
  from the digest the store (or the key) recorded.
- ``published_damage``: the digest of every file of an output, against its
  manifest, before it is copied into the work tree (through the ctime-aware
  stat cache, so a warm check reads nothing).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from palmcast.engine.hashing import StatCache, hash_file, stat_sig, walk_files

Sig = tuple[int, int, int, int]  # size, mtime_ns, inode, ctime_ns


def _files(path: str) -> dict[str, Sig]:
    try:
        st = os.stat(path)
    except OSError:
        return {}
    if not os.path.isdir(path):
        return {"": stat_sig(st)}
    return {rel: stat_sig(s) for rel, s in walk_files(Path(path))}


class InputSnapshot:
    """The stat of every file under each input path (``{input name: path}``)."""

    def __init__(self, inputs: dict[str, str]) -> None:
        self.inputs = inputs
        self.before = {n: _files(p) for n, p in inputs.items()}

    def store_inodes(self, sources: dict[str, dict[str, Any]]) -> frozenset[int]:
        """The inodes of every file of the inputs that come from the store (``sources[name]``
        has a ``key``): files an output may hard-link (``outputs.hash_outputs``)."""
        return frozenset(sig[2] for name, files in self.before.items() if "key" in (sources.get(name) or {})
                         for sig in files.values())

    def modified(self, sources: dict[str, dict[str, Any]], store: Any) -> str | None:
        """The first input the build changed, as ``"input 'x' (path): what"``; None if none.

        ``sources[name]`` says where an input's recorded digests are: ``{"key", "output"}``
        for an upstream artifact, ``{"digest"}`` for an external file.
        """
        manifests: dict[str, Any] = {}  # one read per upstream key, not per file (a merge links thousands)
        for name, path in self.inputs.items():
            before, after = self.before[name], _files(path)
            for rel in sorted(set(before) | set(after)):
                full = os.path.join(path, rel) if rel else path
                a, b = before.get(rel), after.get(rel)
                if a is None or b is None:
                    return f"input '{name}' ({full}): {'added' if a is None else 'removed'} by the stage"
                if a[:3] != b[:3]:
                    return f"input '{name}' ({full}): written by the stage (size or mtime changed)"
                if a[3] != b[3] and not self._same_bytes(full, rel, sources.get(name) or {}, store, manifests):
                    return f"input '{name}' ({full}): its bytes changed under the stage"
        return None

    @staticmethod
    def _same_bytes(full: str, rel: str, src: dict[str, Any], store: Any, manifests: dict[str, Any]) -> bool:
        want: str | None = None
        if "key" in src:
            try:
                if src["key"] not in manifests:
                    manifests[src["key"]] = store.manifest(src["key"])
                o = manifests[src["key"]]["outputs"][src["output"]]
                want = o["digest"] if o["type"] == "file" else o["files"].get(rel, [0, None])[1]
            except Exception:  # noqa: BLE001 - no record to compare with: count it as changed
                want = None
        elif not rel:
            want = src.get("digest")
        return want is not None and hash_file(full) == want


def published_damage(store: Any, key: str, output: str, stat: StatCache) -> str | None:
    """Why output ``output`` of artifact ``key`` may not be published (None: every file's
    digest matches the manifest)."""
    base = store.path(key)
    try:
        o = store.manifest(key)["outputs"][output]
    except KeyError:
        return f"{base}: the manifest has no output {output!r}"
    except Exception as e:  # noqa: BLE001 - StoreError: a damaged manifest
        return str(e).split("; ")[0]
    files = {"": (o["size"], o["digest"])} if o["type"] == "file" else {rel: (v[0], v[1]) for rel, v in o["files"].items()}
    for rel, (size, digest) in files.items():
        p = base / output / rel if rel else base / output
        try:
            st = os.stat(p)
        except OSError:
            return f"{p}: missing"
        if st.st_size != size or stat.digest(os.fspath(p), st) != digest:
            return f"{p}: content differs from the manifest"
    if o["type"] == "dir":
        extra = sorted(set(r for r, _ in walk_files(base / output, follow_links=False)) - set(files))
        if extra:
            return f"{base / output / extra[0]}: not in the manifest"
    return None
