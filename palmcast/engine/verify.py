"""Re-hash artifacts against their manifests; recompute a stage to prove it deterministic."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from typing import TYPE_CHECKING

from palmcast.engine.errors import EngineError
from palmcast.engine.hashing import hash_file, walk_files
from palmcast.engine.store import Store, rmtree

if TYPE_CHECKING:
    from palmcast.engine.project import Project
    from palmcast.engine.spec import Plan


def verify_artifact(store: Store, key: str) -> list[str]:
    """Problems of one artifact (empty when every byte matches its manifest)."""
    base = store.path(key)
    try:
        m = store.manifest(key)
    except EngineError as e:
        return [str(e)]
    problems: list[str] = []
    if m.get("key") != key:
        problems.append(f"{base}: manifest names key {m.get('key')!r}")
    present = {e.name for e in os.scandir(base)} - {"manifest.json"}
    for extra in sorted(present - set(m.get("outputs", {}))):
        problems.append(f"{base / extra}: not in the manifest")
    for name, o in m.get("outputs", {}).items():
        p = base / name
        if o["type"] == "file":
            if p.is_symlink():
                problems.append(f"{p}: a symlink, not the file the manifest lists")
            elif not p.is_file():
                problems.append(f"{p}: missing")
            elif p.stat().st_size != o["size"] or hash_file(p) != o["digest"]:
                problems.append(f"{p}: content differs from the manifest")
            continue
        if p.is_symlink() or not p.is_dir():
            problems.append(f"{p}: " + ("a symlink, not the directory the manifest lists" if p.is_symlink() else "missing"))
            continue
        found = dict(walk_files(p, follow_links=False))
        for rel, (size, digest) in o["files"].items():
            st = found.pop(rel, None)
            if st is None:
                problems.append(f"{p / rel}: " + ("a symlink, not the file the manifest lists"
                                                  if os.path.islink(p / rel) else "missing"))
            elif st.st_size != size or hash_file(p / rel, st.st_size) != digest:
                problems.append(f"{p / rel}: content differs from the manifest")
        for rel in sorted(found):
            problems.append(f"{p / rel}: not in the manifest")
    return problems


def verify_store(store: Store) -> list[str]:
    """Problems of every artifact in the store."""
    out: list[str] = []
    for k in store.keys():
        out.extend(verify_artifact(store, k))
    return out


def recompute(project: Project, plan: Plan, name: str) -> list[str]:
    """Build ``name`` again into a scratch store and compare output digests with the stored artifact.

    Returns the differing files (empty: byte-identical). The stored artifact and
    its upstream artifacts must exist (run the stage first).
    """
    from palmcast.engine.keys import shard_key
    from palmcast.engine.reporter import PlainReporter
    from palmcast.engine.runner import ENGINE_PARENT, Runner, RunOptions

    keyed = project.keymaker.keys(plan, [name])
    k = keyed[name]
    if not project.store.complete(k.key):
        raise EngineError(f"verify --recompute {name}: the stage is not built (run `palmcast run {name}` first)")
    stored = project.store.manifest(k.key)["outputs"]
    scratch = project.root / "artifacts" / ".verify" / k.key
    rmtree(scratch)
    runner = Runner(project, plan, keyed, RunOptions(), PlainReporter(quiet=True))
    runner.prepare(set())
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(x for x in (os.fspath(project.root), ENGINE_PARENT, env.get("PYTHONPATH", "")) if x)
    from palmcast.engine.runner import Unit

    inst = k.instance
    units: list = []
    if inst.shards:
        units = [Unit(f"{name}#shard-{i}-of-{inst.shards}", name, "shard", shard_key(k.key, i, inst.shards), [], (i, inst.shards)) for i in range(inst.shards)]
    units.append(Unit(f"{name}#merge" if inst.shards else name, name, "merge" if inst.shards else "stage", k.key, []))
    job = None
    for u in units:
        job = runner.job(u)
        if u.kind == "merge":
            job["shard_outputs"] = [{o: os.fspath(scratch / s.key / o) for o in inst.outputs} for s in units[:-1]]
        job["verify_into"] = os.fspath(scratch / u.key)
        job["log"] = os.fspath(scratch / f"{u.key}.log")
        r = subprocess.run([sys.executable, "-m", "palmcast.engine.worker"], input=json.dumps(job).encode(), capture_output=True, env=env, cwd=project.root)
        res = json.loads(r.stdout.decode().strip().splitlines()[-1]) if r.stdout.strip() else {}
        if res.get("status") != "built":
            raise EngineError(f"verify --recompute {name}: {u.id} failed: {res.get('error', f'exit {r.returncode}')}; log {job['log']}")
    new = json.loads((scratch / k.key / "manifest.json").read_text())["outputs"]
    diffs: list[str] = []
    for o, a in stored.items():
        b = new.get(o)
        if b is None or a["digest"] != b["digest"]:
            if a.get("type") == "dir" and b is not None and b.get("type") == "dir":
                for rel in sorted(set(a["files"]) | set(b["files"])):
                    if a["files"].get(rel) != b["files"].get(rel):
                        diffs.append(f"{o}/{rel}")
            else:
                diffs.append(o)
    if not diffs:
        rmtree(scratch)
    return diffs

