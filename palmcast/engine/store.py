"""The content-addressed artifact store under ``artifacts/``.

Layout::

    artifacts/<aa>/<key>/<output>...   outputs of one stage instance (or shard)
    artifacts/<aa>/<key>/manifest.json digests, sizes, params, inputs, code, versions, timings
    artifacts/.tmp/<key>.<pid>.<nonce>/ a build in progress (never read as an artifact)
    artifacts/.locks/<key>.lock         per-key lock (flock: the kernel drops it when its holder dies)
    artifacts/latest/<profile>.json     what the latest run of each profile used (status, gc)
    artifacts/latest/<profile>/<stage>  symlink to that stage's artifact

An artifact is complete exactly when ``artifacts/<aa>/<key>/`` exists: it is
built in ``.tmp``, fsynced, and published with one ``rename``; a crash at any
moment leaves at most a ``.tmp`` directory, which the next builder of that key
(holding its lock) removes.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any

from palmcast.engine.errors import StoreError
from palmcast.engine.jsonio import is_str_map, read_file, warn, write_atomic


def manifest_problem(m: Any, key: str) -> str | None:
    """What is wrong with the shape of a manifest (None when it has the shape the engine reads)."""
    if not isinstance(m, dict):
        return f"expected a JSON object, got {type(m).__name__}"
    if m.get("key") != key:
        return f"names key {m.get('key')!r}"
    outs = m.get("outputs")
    if not isinstance(outs, dict):
        return "'outputs' is not a mapping"
    for name, o in outs.items():
        if not isinstance(o, dict) or o.get("type") not in ("file", "dir") or not isinstance(o.get("digest"), str):
            return f"output {name!r} is not a file or dir record"
        if o["type"] == "file" and not isinstance(o.get("size"), int):
            return f"output {name!r} has no size"
        if o["type"] == "dir" and not _file_list(o.get("files")):
            return f"output {name!r} has no file list"
    return None


def _file_list(files: Any) -> bool:
    """Whether a dir output's ``files`` is ``{relpath: [size, digest]}`` (a plain loop: 10,000 entries a call)."""
    if files.__class__ is not dict:
        return False
    for k, v in files.items():
        if k.__class__ is not str or v.__class__ is not list or len(v) != 2 or not isinstance(v[0], int) \
                or v[1].__class__ is not str:
            return False
    return True


def _valid_latest(d: Any) -> bool:
    return is_str_map(d, lambda e: isinstance(e, dict) and isinstance(e.get("key"), str)
                      and isinstance(e.get("components", {}), dict))


def fsync_tree(root: Path) -> None:
    """fsync every file and directory under ``root`` (files first, then dirs bottom-up). Many files
    are synced from threads: each ``fdatasync`` waits for the disk (7.5 ms a file on the 2-core VM,
    75 s for a 10,000-file output) and the waits overlap (0.4 ms a file with 16 threads)."""
    files: list[str] = []
    dirs: list[str] = []
    for dirpath, _dirs, filenames in os.walk(root, topdown=False):
        for f in filenames:
            p = os.path.join(dirpath, f)
            if not os.path.islink(p):
                files.append(p)
        dirs.append(dirpath)
    if len(files) < PARALLEL_SYNC:
        for p in files:
            _sync_file(p)
        for d in dirs:
            fsync_dir(Path(d))
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(SYNC_THREADS) as ex:  # joined on exit: no thread outlives the call
        list(ex.map(_sync_file, files))
        list(ex.map(lambda d: fsync_dir(Path(d)), dirs))


PARALLEL_SYNC = 64  # files: below this, one thread
SYNC_THREADS = 16


def _sync_file(p: str) -> None:
    fd = os.open(p, os.O_RDONLY)
    try:
        (os.fdatasync if hasattr(os, "fdatasync") else os.fsync)(fd)  # data + size; mtime may lag
    finally:
        os.close(fd)


def fsync_dir(d: Path) -> None:
    fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def make_read_only(root: Path) -> None:
    """Clear write bits on every file (stages must not modify their inputs)."""
    for dirpath, _, filenames in os.walk(root):
        for f in filenames:
            p = os.path.join(dirpath, f)
            if not os.path.islink(p):
                mode = os.stat(p).st_mode
                os.chmod(p, stat.S_IMODE(mode) & ~0o222)


def rmtree(p: Path) -> None:
    """Remove a tree even when its files are read-only (only dirs need write bits)."""
    if not os.path.lexists(p):
        return
    import shutil

    def onerror(func, path, exc_info):  # type: ignore[no-untyped-def]
        try:
            os.chmod(os.path.dirname(path), 0o755)
            func(path)
        except FileNotFoundError:
            pass

    shutil.rmtree(p, onerror=onerror)


class Store:
    """Paths, completeness, locks and atomic publication of artifacts."""

    def __init__(self, root: Path, cache_dir: Path | None = None) -> None:
        from palmcast.engine.checked import CheckedArtifacts
        from palmcast.engine.hashing import RACY_NS

        self.base = root / "artifacts"
        self._base_s = os.fspath(self.base)
        # artifacts that passed ``damage``, by their files' signatures (None: check every time)
        self.checked = CheckedArtifacts(cache_dir / "checked.bin" if cache_dir is not None else None, RACY_NS)

    def path(self, key: str) -> Path:
        return self.base / key[:2] / key

    def complete(self, key: str) -> bool:
        return os.path.isdir(os.path.join(self.base, key[:2], key))

    def manifest(self, key: str) -> dict[str, Any]:
        p = self.path(key) / "manifest.json"
        try:
            m = read_file(p)
        except OSError:
            raise StoreError(f"{p}: no such artifact (run the stage first)") from None
        except ValueError as e:
            raise StoreError(f"{p}: corrupt manifest ({e}); `palmcast run` rebuilds the stage") from None
        problem = manifest_problem(m, key)
        if problem:
            raise StoreError(f"{p}: corrupt manifest ({problem}); `palmcast run` rebuilds the stage")
        return m

    def damage(self, key: str, digest: Any = None) -> str | None:
        """Why the complete artifact ``key`` may not be reused (None: it may): its manifest's
        shape, and every file and directory against the manifest (``vouch.check``: type, size,
        the digest of each file no earlier passing check vouches for, no name the manifest does
        not list). An artifact that passed before and whose files and directories are all
        unchanged since passes at once (``checked``). ``digest(path, stat)``: e.g. the stat
        cache's, else a plain hash. ``verify`` re-hashes every byte whatever was checked."""
        if self.checked.passes(self._base_s, key):
            return None
        from palmcast.engine.vouch import check

        before = self.checked.previous(key)
        base_s = os.fspath(self.path(key))
        try:  # before it is read: a change after this shows as another signature next time
            mst = os.stat(f"{base_s}/manifest.json")
        except OSError:
            mst = None
        try:
            m = self.manifest(key)
        except StoreError as e:
            return str(e).split("; ")[0]
        seen: dict[str, tuple[list[str], list[int]]] = {}  # dir -> (names, their signatures as checked)
        problem = check(base_s, m, before, digest, seen)
        if problem is not None:
            return problem
        if mst is not None:  # remembered with the signatures this check saw, not later ones
            names, sigs = seen.setdefault("", ([], []))
            names.insert(0, "manifest.json")
            sigs[0:0] = (mst.st_size, mst.st_mtime_ns, mst.st_ino, mst.st_ctime_ns)
            metrics = m.get("metrics") if isinstance(m.get("metrics"), dict) else {}
            self.checked.record(key, [(d, tuple(ns), sg) for d, (ns, sg) in seen.items()], metrics)
        return None

    def metrics(self, key: str) -> dict[str, Any]:
        """The manifest's ``metrics`` (from the checked cache when ``damage`` passed there)."""
        got = self.checked.metrics(key)
        if got is None:
            got = self.manifest(key).get("metrics", {})
        return got

    def prefetch_checks(self, keys: list[str]) -> None:
        """Take the signatures that ``damage`` of each of ``keys`` compares, in one batch."""
        self.checked.prefetch(self._base_s, keys)

    def save(self) -> None:
        self.checked.save(self._base_s)

    def lock(self, key: str) -> Any:
        """A per-key inter-process lock (flock; released by the kernel if the holder dies)."""
        from palmcast.engine.flock import Lock

        d = os.path.join(self.base, ".locks")
        os.makedirs(d, exist_ok=True)
        return Lock(os.path.join(d, f"{key}.lock"))

    def new_tmp(self, key: str) -> Path:
        d = self.base / ".tmp" / f"{key}.{os.getpid()}.{os.urandom(4).hex()}"
        d.mkdir(parents=True)
        return d

    def scratch(self, key: str) -> Path:
        """The stage's scratch directory for ``key``: kept across failed or interrupted builds
        of that key (so a stage can resume), removed once the key is published."""
        d = self.base / ".scratch" / key
        d.mkdir(parents=True, exist_ok=True)
        return d

    def clean_tmp(self, key: str) -> int:
        """Remove leftovers of earlier builds of ``key`` (call only while holding its lock)."""
        d = self.base / ".tmp"
        n = 0
        if d.is_dir():
            for e in os.scandir(d):
                if e.name.startswith(key + "."):
                    rmtree(Path(e.path))
                    n += 1
        return n

    def sweep_tmp(self) -> list[str]:
        """Remove every ``.tmp`` build whose key lock nobody holds (crash leftovers)."""
        from palmcast.engine.flock import LockTimeout

        d = self.base / ".tmp"
        removed: list[str] = []
        if not d.is_dir():
            return removed
        for e in sorted(os.scandir(d), key=lambda e: e.name):
            key = e.name.split(".")[0]
            lk = self.lock(key)
            try:
                with lk.acquire(timeout=0):
                    if os.path.lexists(e.path):
                        rmtree(Path(e.path))
                        removed.append(e.name)
            except LockTimeout:
                continue
        return removed

    def publish(self, tmp: Path, key: str, replace: bool = False) -> Path:
        """fsync ``tmp`` and rename it to the artifact path (``replace``: swap out an existing one)."""
        final = self.path(key)
        final.parent.mkdir(parents=True, exist_ok=True)
        fsync_tree(tmp)
        if replace and final.exists():
            trash = self.base / ".tmp" / f"{key}.{os.getpid()}.{os.urandom(4).hex()}.old"
            os.rename(final, trash)
            os.rename(tmp, final)
            rmtree(trash)
        else:
            os.rename(tmp, final)
        fsync_dir(final.parent)
        return final

    def remove(self, key: str) -> None:
        """Remove artifact ``key`` so that a kill at any moment leaves it whole or gone: it is
        renamed out of the store (into ``.tmp``, where ``sweep_tmp`` and the next build of the
        key remove leftovers) before a single file of it is deleted (call holding its lock)."""
        final = self.path(key)
        if not os.path.lexists(final):
            return
        gone = self.base / ".tmp" / f"{key}.{os.getpid()}.{os.urandom(4).hex()}.gone"
        gone.parent.mkdir(parents=True, exist_ok=True)
        os.rename(final, gone)
        fsync_dir(final.parent)
        rmtree(gone)

    def keys(self) -> list[str]:
        """Every complete artifact key in the store."""
        out: list[str] = []
        if not self.base.is_dir():
            return out
        for d in os.scandir(self.base):
            if len(d.name) == 2 and d.is_dir():
                out.extend(e.name for e in os.scandir(d.path) if e.is_dir())
        return sorted(out)

    # -------------------------------------------------------------- latest index

    def latest_file(self, profile: str) -> Path:
        return self.base / "latest" / f"{profile}.json"

    def latest(self, profile: str) -> dict[str, Any]:
        """The profile's latest index; a missing or damaged one reads as empty (it is rebuilt by runs)."""
        f = self.latest_file(profile)
        try:
            d = read_file(f)
        except FileNotFoundError:
            return {}
        except (OSError, ValueError):
            d = None
        if not _valid_latest(d):
            warn(f, "damaged latest index ignored; the next run rewrites it")
            return {}
        return d

    def latest_profiles(self) -> list[str]:
        d = self.base / "latest"
        return sorted(p.stem for p in d.glob("*.json")) if d.is_dir() else []

    def update_latest(self, profile: str, entries: dict[str, dict[str, Any]]) -> None:
        """Merge ``{stage: {key, components, shards}}`` into the profile's index and refresh its links."""
        f = self.latest_file(profile)
        cur = self.latest(profile)
        links = f.parent / profile
        same = lambda a, b: a is not None and a["key"] == b["key"] and a["components"] == b["components"]  # noqa: E731
        if all(same(cur.get(s), e) and os.path.lexists(links / s) for s, e in entries.items()):
            return  # nothing new (a no-op run writes nothing here)
        from palmcast.engine.flock import Lock

        f.parent.mkdir(parents=True, exist_ok=True)
        with Lock(os.fspath(f) + ".lock"):
            cur = self.latest(profile)
            cur.update(entries)
            write_atomic(f, json.dumps(cur, sort_keys=True, indent=1))
            links = f.parent / profile
            links.mkdir(exist_ok=True)
            for stage, e in entries.items():
                link = links / stage
                target = os.path.relpath(self.path(e["key"]), links)
                tmpl = links / f".{stage}.{os.getpid()}.tmp"
                if os.path.lexists(tmpl):
                    os.unlink(tmpl)
                try:
                    os.symlink(target, tmpl)
                    os.replace(tmpl, link)
                except OSError:
                    if os.path.lexists(tmpl):
                        os.unlink(tmpl)
                    raise
