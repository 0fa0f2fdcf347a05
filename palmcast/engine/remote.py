"""Push artifacts to a remote and pull them back, keyed exactly as in the local store.

Remote layout (below the remote's URL)::

    objects/<aa>/<digest>        one file's bytes, named by its BLAKE3 digest (shared by every
                                 artifact that holds those bytes: sent once)
    entries/<aa>/<key>.json      the artifact ``key``: its manifest, in an envelope carrying the
                                 manifest's own BLAKE3

Push sends the missing objects first and each entry last, so a push cut short (the server killed,
the network gone, Ctrl-C) leaves objects that nothing names yet and never an entry whose bytes
are missing; the next push lists what is there and sends the rest. Two clones pushing one key
write the same objects under the same names and each a whole entry (one PUT, or one rename):
whichever lands last is the entry, and both are valid.

Pull fetches the entries of the keys a plan still needs, then their objects, and checks every
file's size and digest against the manifest before the artifact enters the store: into
``artifacts/.tmp/``, then published with one rename under the key's lock, as a build is. An
artifact with a damaged entry, a missing object or a file whose digest differs is refused with
one line and left for the runner to build. While a pull runs, its keys are leased (lease.py), as a
run's are, and their key locks held: a concurrent ``gc`` neither removes what the pull placed nor
sweeps its temporary trees.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import blake3

from palmcast.engine.keys import shard_key
from palmcast.engine.remote_pack import Mismatch, index_problem, unpack
from palmcast.engine.remote_pack import build as build_pack
from palmcast.engine.remote_pack import plan as pack_plan
from palmcast.engine.store import make_read_only, manifest_problem, rmtree

if TYPE_CHECKING:
    from palmcast.engine.keys import Keyed
    from palmcast.engine.project import Project

ENTRY_FORMAT = 1
LARGE = 32 << 20  # a file above this goes by itself, streamed (not held in memory)
BATCH_BYTES = 96 << 20  # the bytes held in memory by one concurrent batch


def object_name(digest: str) -> str:
    return f"objects/{digest[:2]}/{digest}"


def entry_name(key: str) -> str:
    return f"entries/{key[:2]}/{key}.json"


def unit_labels(keyed: dict[str, Keyed]) -> dict[str, str]:
    """Every unit key of a plan (stages, their shards) -> the unit's name, for messages."""
    out: dict[str, str] = {}
    for name, k in keyed.items():
        n = k.instance.shards or 0
        for i in range(n):
            out[shard_key(k.key, i, n)] = f"{name}#shard-{i}-of-{n}"
        out[k.key] = name
    return out


def manifest_files(m: dict[str, Any]) -> dict[str, tuple[int, str]]:
    """``{relpath in the artifact: (size, digest)}`` of every output file a manifest names."""
    out: dict[str, tuple[int, str]] = {}
    for name, o in m["outputs"].items():
        if o["type"] == "file":
            out[name] = (o["size"], o["digest"])
        else:
            for rel, (size, d) in o["files"].items():
                out[f"{name}/{rel}"] = (size, d)
    return out


def _sealed(manifest: bytes, packs: dict[str, Any]) -> str:
    """The entry's own digest: over the manifest's bytes and the packs' index."""
    return blake3.blake3(manifest + b"\0" + json.dumps(packs, sort_keys=True).encode()).hexdigest()


def envelope(key: str, manifest: bytes, packs: dict[str, Any]) -> bytes:
    return json.dumps({"format": ENTRY_FORMAT, "key": key, "blake3": _sealed(manifest, packs),
                       "manifest": manifest.decode(), "packs": packs}).encode()


def open_envelope(key: str, raw: bytes) -> tuple[bytes, dict[str, Any], dict[str, Any]] | str:
    """(the manifest's bytes, the manifest, the packs' index), or what is wrong with the entry."""
    try:
        e = json.loads(raw)
        text = e["manifest"].encode()
        packs = e.get("packs", {})
        ok = e.get("format") == ENTRY_FORMAT and e.get("key") == key and isinstance(e.get("blake3"), str)
        sealed = ok and _sealed(text, packs) == e["blake3"]
    except (ValueError, KeyError, TypeError, AttributeError, UnicodeError):
        return "the entry is not a palmcast remote entry (truncated or damaged)"
    if not ok:
        return "the entry names another key or format"
    if not sealed:
        return "the entry's manifest differs from its digest (damaged)"
    try:
        m = json.loads(text)
    except ValueError:
        return "the entry's manifest is not JSON"
    problem = manifest_problem(m, key) or index_problem(packs, manifest_files(m))
    return f"the entry is malformed ({problem})" if problem else (text, m, packs)


def entry_keys(listing: dict[str, Any]) -> set[str]:
    return {n.rsplit("/", 1)[1][:-5] for n in listing if n.startswith("entries/") and n.endswith(".json")}


def _batches(items: list[Any], size_of: Callable[[Any], int]) -> list[list[Any]]:
    out: list[list[Any]] = [[]]
    total = 0
    for it in items:
        s = size_of(it)
        if out[-1] and total + s > BATCH_BYTES:
            out.append([])
            total = 0
        out[-1].append(it)
        total += s
    return [b for b in out if b]


# ------------------------------------------------------------------ push


def push(project: Project, be: Any, labels: dict[str, str], say: Callable[[str], None]) -> dict[str, int]:
    """Send the artifacts of ``labels``' keys that the local store holds and the remote lacks."""
    store = project.store
    local: list[str] = []
    absent = 0
    for k, label in labels.items():
        if not store.complete(k):
            absent += 1
            continue
        d = store.damage(k, project.keymaker.stat.digest)
        if d:
            say(f"palmcast: warning: not pushing {label}: {d} (`palmcast run` rebuilds it)")
            continue
        local.append(k)
    stats = {"entries": 0, "objects": 0, "bytes": 0, "already": 0, "not_built": absent}
    if not local:
        return stats
    be.check()
    have = entry_keys(be.list("entries/"))
    todo = [k for k in local if k not in have]
    stats["already"] = len(local) - len(todo)
    if not todo:
        return stats
    remote_objects = {**be.list("objects/"), **be.list("packs/")}
    manifests: dict[str, bytes] = {}
    packs: dict[str, dict[str, Any]] = {}  # key -> its entry's index of packs
    bad: set[str] = set()  # keys with a file whose bytes differ from the manifest: never pushed
    send: dict[str, tuple[str, int]] = {}  # loose digest -> (local path, size)
    pending: dict[str, bytes] = {}  # packs built, not yet sent
    for k in todo:
        raw = (store.path(k) / "manifest.json").read_bytes()
        manifests[k] = raw
        files = manifest_files(json.loads(raw))
        base = os.fspath(store.path(k))
        packs[k] = {}
        try:
            for group in pack_plan(files):
                name, data, index = build_pack(base, group, files)
                packs[k][name] = index
                if name not in remote_objects and name not in pending:
                    pending[name] = data
        except Mismatch:
            bad.add(k)
            continue
        packed = {r for idx in packs[k].values() for r, _o, _s in idx}
        for rel, (size, dg) in files.items():
            on = remote_objects.get(object_name(dg))
            if rel not in packed and (on is None or on[0] != size) and dg not in send:  # a truncated copy is sent again
                send[dg] = (os.path.join(base, rel), size)
        if sum(len(b) for b in pending.values()) > BATCH_BYTES:
            _send(be, pending, stats)
    _send(be, pending, stats)
    bad_digests: set[str] = set()
    items = sorted(send.items(), key=lambda t: t[1][0])
    for dg, (path, size) in [t for t in items if t[1][1] > LARGE]:
        from palmcast.engine.hashing import hash_file

        if hash_file(path, size) != dg:
            bad_digests.add(dg)
            continue
        be.put_file(object_name(dg), path)
        stats["objects"] += 1
        stats["bytes"] += size
    for batch in _batches([t for t in items if t[1][1] <= LARGE], lambda t: t[1][1]):
        data: dict[str, bytes] = {}
        for dg, (path, _size) in batch:
            with open(path, "rb") as f:
                b = f.read()
            if blake3.blake3(b).hexdigest() != dg:  # never upload bytes under a digest they do not have
                bad_digests.add(dg)
                continue
            data[object_name(dg)] = b
        be.put_many(data)
        stats["objects"] += len(data)
        stats["bytes"] += sum(len(b) for b in data.values())
    entries: dict[str, bytes] = {}
    for k in todo:
        if k in bad or (bad_digests and any(dg in bad_digests for _s, dg in manifest_files(json.loads(manifests[k])).values())):
            say(f"palmcast: warning: not pushing {labels[k]}: a file differs from its manifest digest "
                "(`palmcast verify` names it)")
            continue
        entries[entry_name(k)] = envelope(k, manifests[k], packs[k])
    be.put_many(entries)  # last: only now are these artifacts visible on the remote
    stats["entries"] = len(entries)
    return stats


def _send(be: Any, pending: dict[str, bytes], stats: dict[str, int]) -> None:
    if pending:
        be.put_many(pending)
        stats["objects"] += len(pending)
        stats["bytes"] += sum(len(b) for b in pending.values())
        pending.clear()


# ------------------------------------------------------------------ pull


def wanted(project: Project, keyed: dict[str, Keyed], on_remote: set[str], everything: bool) -> list[str]:
    """The keys to fetch: every stage of the plan that the store lacks and the remote has (a run
    builds every stage of its plan that the store lacks) and, of a stage that must be built, the
    shards the remote has; with ``everything`` also the shards of the stages fetched whole."""
    store = project.store
    out: list[str] = []
    for k in keyed.values():
        n = k.instance.shards or 0
        whole = not store.complete(k.key) and k.key in on_remote
        if whole:
            out.append(k.key)
        if n and (everything or not (whole or store.complete(k.key))):
            out.extend(sk for sk in (shard_key(k.key, i, n) for i in range(n))
                       if sk in on_remote and not store.complete(sk))
    return out


def pull(project: Project, be: Any, keys: list[str], labels: dict[str, str],
         say: Callable[[str], None]) -> dict[str, Any]:
    """Fetch, verify and publish the artifacts ``keys``; one line per refused artifact."""
    store = project.store
    stats: dict[str, Any] = {"pulled": [], "refused": {}, "files": 0, "bytes": 0}
    if not keys:
        return stats
    raw = be.get_many([entry_name(k) for k in keys])
    ok: dict[str, tuple[bytes, dict[str, Any], dict[str, Any]]] = {}
    for k in keys:
        r = raw.get(entry_name(k))
        if r is None:
            continue  # another pusher's gc removed it since the listing: build it
        got = open_envelope(k, r)
        if isinstance(got, str):
            _refuse(stats, say, be, labels, k, f"{entry_name(k)}: {got}")
        else:
            ok[k] = got
    from palmcast.engine.flock import LockTimeout
    from palmcast.engine.lease import take_lease

    # gc keeps what a pull places (its lease), and leaves its temporary trees alone (their key
    # locks held, as a build holds its key's); a key whose lock another process holds is being
    # built or pulled there: left to it
    owner = _Pulling()  # the lease lasts while this lives
    release = take_lease(owner, store, set(ok))
    locks: dict[str, Any] = {}
    tmps: dict[str, Path] = {}
    try:
        for k in ok:
            lk = store.lock(k)
            try:
                locks[k] = lk.acquire(timeout=0)
            except LockTimeout:
                continue
            tmps[k] = store.new_tmp(k)
        ok = {k: v for k, v in ok.items() if k in locks}
        _fetch_objects(be, ok, tmps, stats, labels, say)
        for k, (text, m, _packs) in ok.items():
            if k in stats["refused"]:
                continue
            _finish(tmps[k], text, m)
            if not store.complete(k):
                store.publish(tmps.pop(k), k)
            locks.pop(k).release()  # published: the lease alone keeps it from gc now
            stats["pulled"].append(k)
    finally:
        for t in tmps.values():
            rmtree(t)
        for lk in locks.values():
            lk.release()
        release()
    return stats


class _Pulling:
    """The owner of a pull's lease (released when the pull ends)."""


def _refuse(stats: dict[str, Any], say: Callable[[str], None], be: Any, labels: dict[str, str], key: str, why: str) -> None:
    if key in stats["refused"]:
        return
    stats["refused"][key] = why
    say(f"palmcast: {be.spec.describe()}: refused {labels.get(key, key)} ({key[:12]}): {why}; building it locally")


def _fetch_objects(be: Any, ok: dict[str, tuple[bytes, dict[str, Any], dict[str, Any]]], tmps: dict[str, Path],
                   stats: dict[str, Any], labels: dict[str, str], say: Callable[[str], None]) -> None:
    first: dict[str, tuple[str, str, int]] = {}  # digest -> (key, rel, size): fetched once
    copies: list[tuple[str, str, str]] = []  # (key, rel, digest) of later files with the same bytes
    dirs: set[str] = set()

    def dest(k: str, rel: str) -> str:
        p = os.path.join(tmps[k], rel)
        d = os.path.dirname(p)
        if d not in dirs:
            os.makedirs(d, exist_ok=True)
            dirs.add(d)
        return p

    _fetch_packs(be, ok, stats, labels, say, dest)
    for k, (_t, m, packs) in ok.items():
        packed = {r for idx in packs.values() for r, _o, _s in idx}
        for rel, (size, dg) in manifest_files(m).items():
            if rel in packed:
                continue
            if dg in first:
                copies.append((k, rel, dg))
            else:
                first[dg] = (k, rel, size)
    items = sorted(first.items(), key=lambda t: (t[1][0], t[1][1]))
    for dg, (k, rel, size) in [t for t in items if t[1][2] > LARGE]:
        from palmcast.engine.hashing import hash_file

        p = dest(k, rel)
        if not be.get_file(object_name(dg), p):
            _refuse(stats, say, be, labels, k, f"{rel}: object {dg[:12]} is missing on the remote")
        elif os.path.getsize(p) != size or hash_file(p, size) != dg:
            _refuse(stats, say, be, labels, k, f"{rel}: the remote's bytes differ from the manifest digest")
        else:
            stats["files"] += 1
            stats["bytes"] += size
    for batch in _batches([t for t in items if t[1][2] <= LARGE], lambda t: t[1][2]):
        got = be.get_many([object_name(dg) for dg, _ in batch])
        for dg, (k, rel, size) in batch:
            b = got[object_name(dg)]
            if b is None:
                _refuse(stats, say, be, labels, k, f"{rel}: object {dg[:12]} is missing on the remote")
            elif len(b) != size or blake3.blake3(b).hexdigest() != dg:
                _refuse(stats, say, be, labels, k, f"{rel}: the remote's bytes differ from the manifest digest")
            elif k not in stats["refused"]:
                with open(dest(k, rel), "wb") as f:
                    f.write(b)
                stats["files"] += 1
                stats["bytes"] += size
    import shutil

    for k, rel, dg in copies:
        src_k, src_rel, _size = first[dg]
        if src_k in stats["refused"] and not os.path.exists(os.path.join(tmps[src_k], src_rel)):
            _refuse(stats, say, be, labels, k, f"{rel}: its bytes came with a refused artifact")
        elif k not in stats["refused"]:
            shutil.copyfile(os.path.join(tmps[src_k], src_rel), dest(k, rel))
            stats["files"] += 1


def _fetch_packs(be: Any, ok: dict[str, tuple[bytes, dict[str, Any], dict[str, Any]]], stats: dict[str, Any],
                 labels: dict[str, str], say: Callable[[str], None], dest: Callable[[str, str], str]) -> None:
    """Every pack the entries name, fetched once, each file in it checked against the manifest."""
    users: dict[str, list[str]] = {}  # pack -> the keys whose entries name it
    sizes: dict[str, int] = {}
    for k, (_t, _m, packs) in ok.items():
        for name, idx in packs.items():
            users.setdefault(name, []).append(k)
            sizes[name] = sum(e[2] for e in idx)
    for batch in _batches(sorted(users), lambda n: sizes[n]):
        got = be.get_many(batch)
        for name in batch:
            data = got[name]
            for k in users[name]:
                if data is None:
                    _refuse(stats, say, be, labels, k, f"{name.rsplit('/', 1)[1][:12]}: pack is missing on the remote")
                    continue
                m, packs = ok[k][1], ok[k][2]
                for rel, b in unpack(data, packs[name], manifest_files(m)):
                    if b is None:
                        _refuse(stats, say, be, labels, k, f"{rel}: the remote's bytes differ from the manifest digest")
                    if k in stats["refused"]:
                        break
                    with open(dest(k, rel), "wb") as f:
                        f.write(b)
                    stats["files"] += 1
                    stats["bytes"] += len(b)


def _finish(tmp: Path, text: bytes, m: dict[str, Any]) -> None:
    """The pulled artifact as a build leaves it: every output (an empty directory output too), its
    manifest, the files' recorded mtimes (the store's cheap reuse check compares them), read-only."""
    for name, o in m["outputs"].items():
        if o["type"] == "dir":
            os.makedirs(tmp / name, exist_ok=True)
    (tmp / "manifest.json").write_bytes(text)
    mtimes = m.get("mtimes") if isinstance(m.get("mtimes"), dict) else {}
    for rel, ns in mtimes.items():
        p = tmp / rel
        if isinstance(ns, int) and p.is_file():
            os.utime(p, ns=(ns, ns))
    make_read_only(tmp)
