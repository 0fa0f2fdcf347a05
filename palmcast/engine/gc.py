"""Garbage collection: remove artifacts that no recent run of any profile uses."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

from palmcast.engine.keys import shard_key
from palmcast.engine.store import rmtree

if TYPE_CHECKING:
    from palmcast.engine.project import Project


def _with_shards(key: str, comp: dict[str, Any]) -> set[str]:
    n = comp.get("shards")
    return {key} | ({shard_key(key, i, n) for i in range(n)} if n else set())


def live_keys(project: Project, keep_last: int) -> set[str]:
    """Keys used by the latest-index of every profile and by the last ``keep_last`` runs of each profile."""
    store = project.store
    keep: set[str] = set()
    for prof in store.latest_profiles():
        for e in store.latest(prof).values():
            keep |= _with_shards(e["key"], e.get("components", {}))
    runs = sorted((project.root / "runs").glob("*.json"), reverse=True)
    per_profile: dict[str, int] = {}
    for r in runs:
        try:
            rec = json.loads(r.read_text())
        except (OSError, ValueError):
            continue
        prof = rec.get("profile", "")
        if per_profile.get(prof, 0) >= keep_last:
            continue
        per_profile[prof] = per_profile.get(prof, 0) + 1
        for st in rec.get("stages", {}).values():
            keep.add(st.get("key", ""))
            for u in (st.get("units") or {}).values():
                keep.add(u.get("key", ""))
    return keep


def collect(project: Project, keep_last: int = 1, dry_run: bool = False) -> tuple[list[str], int]:
    """Remove (or list, with ``dry_run``) every unreferenced artifact; returns (removed keys, kept count)."""
    store = project.store
    keep = live_keys(project, keep_last)
    all_keys = store.keys()
    dead = [k for k in all_keys if k not in keep]
    if not dry_run:
        for k in dead:
            with store.lock(k):
                rmtree(store.path(k))
        store.sweep_tmp()
        rmtree(store.base / ".verify")
        prune_stat_cache(project)
    return dead, len(all_keys) - len(dead)


def prune_stat_cache(project: Project) -> int:
    """Drop stat-cache entries of files that no longer exist; returns how many."""
    import os

    from palmcast.engine.hashing import StatCache

    cache = StatCache(project.cache_dir / "statcache.json")
    gone = [p for p in cache.entries if not os.path.exists(p)]
    for p in gone:
        del cache.entries[p]
    cache.dirty = bool(gone)
    cache.save()
    return len(gone)
