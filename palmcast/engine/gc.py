"""Garbage collection: remove artifacts that no recent run of any profile uses, and the
scratch directories (``artifacts/.scratch/<key>``) of builds that no profile would resume."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

from palmcast.engine.jsonio import is_str_map, read_file, warn
from palmcast.engine.keys import shard_key
from palmcast.engine.lease import protected
from palmcast.engine.store import rmtree

if TYPE_CHECKING:
    from palmcast.engine.project import Project


def _with_shards(key: str, comp: dict[str, Any]) -> set[str]:
    n = comp.get("shards")
    return {key} | ({shard_key(key, i, n) for i in range(n)} if n else set())


def forgotten(project: Project, patterns: list[str]) -> list[str]:
    """Named runs (not profiles) whose name matches one of ``patterns`` (globs): ``gc --forget``."""
    import fnmatch

    return [n for n in project.store.latest_profiles()
            if n not in project.spec.profiles and any(fnmatch.fnmatchcase(n, p) for p in patterns)]


def live_keys(project: Project, keep_last: int, profiles: list[str] | None = None,
              forget: list[str] = ()) -> set[str]:
    """Keys used by the latest-index of every profile and named run, by the last ``keep_last`` runs of
    each (profile or name), and by what each profile's plan would build now; ``profiles``: only those
    profiles' own (``gc --profile``); ``forget``: named runs to drop."""
    store = project.store
    keep: set[str] = current_keys(project, profiles)
    for prof in store.latest_profiles():
        if prof in forget or (profiles is not None and prof not in profiles):
            continue
        for e in store.latest(prof).values():
            keep |= _with_shards(e["key"], e.get("components", {}))
    runs = sorted((project.root / "runs").glob("*.json"), reverse=True)
    per_profile: dict[str, int] = {}
    for r in runs:
        try:
            rec = read_file(r)
        except (OSError, ValueError):
            rec = None
        if not valid_record(rec):
            warn(r, "damaged run record ignored by gc")
            continue
        label = rec.get("name") or rec.get("profile", "")
        if profiles is not None and rec.get("profile", "") not in profiles:
            continue
        # the last N runs of each name *and settings*: runs that shared a name with other overrides (before
        # names carried their settings) each keep what their record needs
        prof = label + "\0" + json.dumps(rec.get("overrides") or {}, sort_keys=True, default=str)
        if per_profile.get(prof, 0) >= keep_last or label in forget:
            continue
        per_profile[prof] = per_profile.get(prof, 0) + 1
        for st in rec["stages"].values():
            keep.add(st.get("key", ""))
            for u in (st.get("units") or {}).values():
                keep.add(u.get("key", ""))
    return keep


def valid_record(rec: Any) -> bool:
    """Whether a run record has the shape gc reads (``stages``: name -> {key, units})."""
    return (isinstance(rec, dict) and isinstance(rec.get("profile", ""), str)
            and is_str_map(rec.get("stages"), lambda s: isinstance(s, dict) and isinstance(s.get("key", ""), str)
                           and (s.get("units") is None or is_str_map(s["units"], lambda u: isinstance(u, dict) and isinstance(u.get("key", ""), str)))))


def current_keys(project: Project, profiles: list[str] | None = None) -> set[str]:
    """Unit keys (stages and their shards) that each profile's plan would build now; a profile
    whose plan cannot be keyed here (e.g. the paper data is absent) contributes none."""
    out: set[str] = set()
    for prof in profiles if profiles is not None else project.spec.profiles:
        try:
            keyed = project.keymaker.keys(project.plan(prof))
        except Exception:  # noqa: BLE001 - an unkeyable profile resumes nothing here
            continue
        for k in keyed.values():
            out |= _with_shards(k.key, k.components)
    return out


def orphaned_scratch(project: Project, keep: set[str]) -> list[str]:
    """Scratch keys that are neither built (``keep``) nor what any profile would build now."""
    d = project.store.base / ".scratch"
    if not d.is_dir():
        return []
    present = sorted(e.name for e in d.iterdir() if e.is_dir())
    if not present:
        return []
    wanted = keep | current_keys(project)
    return [k for k in present if k not in wanted]


def collect(project: Project, keep_last: int = 1, dry_run: bool = False, profiles: list[str] | None = None,
            forget: list[str] = ()) -> tuple[list[str], int, list[str]]:
    """Remove (or list, with ``dry_run``) every unreferenced artifact and orphaned scratch directory;
    returns (removed artifact keys, kept artifact count, removed scratch keys). With ``profiles``,
    only those profiles' latest builds and recent runs keep artifacts (scratch that any profile
    would resume is kept either way: it is a build in progress, not an old result). ``forget``: globs
    of named runs whose latest index is dropped first (their artifacts go unless something else uses them)."""
    store = project.store
    with protected(store) as leased:  # a running plan's keys stay, and no run starts meanwhile
        return _collect(project, keep_last, dry_run, leased, profiles, forget)


def _collect(project: Project, keep_last: int, dry_run: bool, leased: set[str] | None,
             profiles: list[str] | None = None, forget: list[str] = ()) -> tuple[list[str], int, list[str]]:
    from palmcast.engine.flock import LockTimeout

    store = project.store
    names = forgotten(project, list(forget))
    keep = live_keys(project, keep_last, profiles, names)
    all_keys = store.keys()
    if leased is None:
        return [], len(all_keys), []
    if not dry_run:
        for n in names:
            rmtree(store.base / "latest" / n)
            store.latest_file(n).unlink(missing_ok=True)
    keep |= leased
    dead = [k for k in all_keys if k not in keep]
    scratch = orphaned_scratch(project, keep)
    if not dry_run:
        for k in dead:
            with store.lock(k):
                store.remove(k)
        swept = []
        for k in scratch:
            lock = store.lock(k)
            try:
                lock.acquire(timeout=0)  # a build holding it is using its scratch: leave it
            except LockTimeout:
                continue
            try:
                rmtree(store.base / ".scratch" / k)
                swept.append(k)
            finally:
                lock.release()
        scratch = swept
        store.sweep_tmp()
        rmtree(store.base / ".verify")
        prune_stat_cache(project)
    return dead, len(all_keys) - len(dead), scratch


def prune_stat_cache(project: Project) -> int:
    """Drop stat-cache entries of files that no longer exist; returns how many."""
    import os

    from palmcast.engine.hashing import StatCache
    from palmcast.engine.treecache import prune

    prune(project.cache_dir / "trees")  # the directory caches of inputs that are gone
    cache = StatCache(project.cache_dir / "statcache.json")
    gone = [p for p in cache.entries if not os.path.exists(p)]
    for p in gone:
        del cache.entries[p]
    cache.dirty = bool(gone)
    cache.save()
    return len(gone)
