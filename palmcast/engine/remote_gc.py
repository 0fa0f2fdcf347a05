"""``palmcast gc --remote NAME``: remove from a remote what no run record of this project names.

A remote may be shared with other clones and other projects, so nothing is removed unless asked,
and what is removed is decided by this project's records alone (every run record, every
profile's and named run's latest index, the leases of running plans): an entry that none of them
names goes, and then every object that no remaining entry names and that is older than
``GRACE_S`` (a push in progress sends its objects before its entry: a younger object may be one
that a running push is about to name).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from palmcast.engine.remote import (
    entry_keys,
    entry_name,
    manifest_files,
    object_name,
    open_envelope,
)

if TYPE_CHECKING:
    from palmcast.engine.project import Project

GRACE_S = 3600.0


def remote_collect(project: Project, be: Any, dry_run: bool) -> dict[str, Any]:
    from palmcast.engine.gc import live_keys
    from palmcast.engine.lease import protected

    with protected(project.store) as leased:
        keep = live_keys(project, 10**9) | (leased or set())
        keep_all = leased is None  # the leases cannot be read: keep everything, as local gc does
    be.check()
    listing = be.list("entries/")
    present = entry_keys(listing)
    dead = [] if keep_all else sorted(k for k in present if k not in keep)
    live = sorted(present - set(dead))
    referenced: set[str] = set()
    raw = be.get_many([entry_name(k) for k in live])
    unreadable = 0
    for k in live:
        r = raw.get(entry_name(k))
        got = open_envelope(k, r) if r is not None else "gone"
        if isinstance(got, str):
            unreadable += 1  # its objects cannot be told: keep every object (below) rather than guess
            continue
        packed = {r for idx in got[2].values() for r, _o, _s in idx}
        referenced.update(object_name(dg) for r, (_s, dg) in manifest_files(got[1]).items() if r not in packed)
        referenced.update(got[2])
    objects = {**be.list("objects/"), **be.list("packs/")}
    now = time.time()
    orphans = [] if unreadable or keep_all else sorted(
        n for n, (_size, mtime) in objects.items() if n not in referenced and now - mtime > GRACE_S)
    if not dry_run:
        be.delete([entry_name(k) for k in dead])  # entries first: an artifact is never half there
        be.delete(orphans)
    return {"entries": dead, "objects": len(orphans), "bytes": sum(objects[n][0] for n in orphans),
            "kept": len(live), "unreadable": unreadable}
