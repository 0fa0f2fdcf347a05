"""Why a stage is stale: the difference between the key components it was
last built with (``artifacts/latest/<profile>.json``) and the current ones."""

from __future__ import annotations

import json
from typing import Any

from palmcast.engine.keys import Keyed
from palmcast.engine.spec import Plan
from palmcast.engine.store import Store


def _flat(d: Any, prefix: str) -> dict[str, Any]:
    if isinstance(d, dict) and d:
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix or "(params)": d}


def _show(v: Any) -> str:
    return json.dumps(v) if not isinstance(v, str) else repr(v)


def _same(a: Any, b: Any) -> bool:
    """Equal as the key sees them: by canonical JSON, so 1, 1.0 and true differ (Python's == says not)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def diff(old: dict[str, Any], new: dict[str, Any], params_prefix: str = "") -> list[str]:
    """Human-readable differences between two key-component records, most telling first."""
    causes: list[str] = []
    if old.get("schema") != new.get("schema"):
        causes.append(f"the engine's key schema changed ({old.get('schema')} -> {new.get('schema')})")
    op, np_ = _flat(old.get("params"), params_prefix), _flat(new.get("params"), params_prefix)
    for k in sorted(set(op) | set(np_)):
        if k not in op:
            causes.append(f"param {k} added: {_show(np_[k])}")
        elif k not in np_:
            causes.append(f"param {k} removed (was {_show(op[k])})")
        elif not _same(op[k], np_[k]):
            causes.append(f"param {k} changed: {_show(op[k])} -> {_show(np_[k])}")
    oc, nc = old.get("code", {}), new.get("code", {})
    for f in sorted(set(oc) | set(nc)):
        if f not in oc:
            causes.append(f"source {f} is now imported")
        elif f not in nc:
            causes.append(f"source {f} is no longer imported")
        elif oc[f] != nc[f]:
            causes.append(f"source {f} changed")
    oi, ni = old.get("inputs", {}), new.get("inputs", {})
    for n in sorted(set(oi) | set(ni)):
        if n not in oi:
            causes.append(f"input '{n}' added")
        elif n not in ni:
            causes.append(f"input '{n}' removed")
        elif oi[n] != ni[n]:
            a, b = oi[n], ni[n]
            if "stage" in b and "stage" in a and (a.get("from"), a.get("output")) == (b.get("from"), b.get("output")):
                causes.append(f"input '{n}' changed: {b['from']} has a new key")
            elif "path" in b and a.get("path") == b.get("path"):
                causes.append(f"input '{n}' content changed ({b['path']})")
            else:
                src = lambda r: f"{r['from']}.{r['output']}" if "stage" in r else r.get("path")  # noqa: E731
                causes.append(f"input '{n}' now reads {src(b)} (was {src(a)})")
    od, nd = old.get("deps", {}), new.get("deps", {})
    for f in sorted(set(od) | set(nd)):
        if f not in od:
            causes.append(f"deps file {f} added")
        elif f not in nd:
            causes.append(f"deps file {f} removed")
        elif od[f] != nd[f]:
            causes.append(f"deps file {f} changed")
    ok, nk = old.get("packages", {}), new.get("packages", {})
    for p in sorted(set(ok) | set(nk)):
        if ok.get(p) != nk.get(p):
            causes.append(f"package {p} {ok.get(p, 'absent')} -> {nk.get(p, 'absent')}")
    for field in ("entry", "variant", "outputs", "shards", "python"):
        if old.get(field) != new.get(field):
            causes.append(f"{field} changed: {_show(old.get(field))} -> {_show(new.get(field))}")
    return causes


def params_prefix(plan: Plan, name: str) -> str:
    p = plan.spec.stages[plan.instances[name].template].get("params")
    return p if isinstance(p, str) else ""


def explain_all(plan: Plan, keyed: dict[str, Keyed], store: Store) -> dict[str, dict[str, Any]]:
    """``{stage: {"state": "up-to-date"|"stale", "key", "causes": [...]}}`` in topological order."""
    # a named run compares with its own last run, else with the profile's (what --set changes)
    latest = {**store.latest(plan.profile), **(store.latest(plan.name) if plan.name else {})}
    out: dict[str, dict[str, Any]] = {}
    store.prefetch_checks([k.key for k in keyed.values()])
    for name, k in keyed.items():
        damage = store.damage(k.key) if store.complete(k.key) else None
        if store.complete(k.key) and damage is None:
            out[name] = {"state": "up-to-date", "key": k.key, "causes": []}
            continue
        prev = latest.get(name)
        if damage is not None:
            causes = [f"artifact damaged: {damage}"]
        elif prev is None:
            causes = [f"never built in profile '{plan.profile}'"]
        elif prev["key"] == k.key:
            causes = [f"artifact {k.key} is missing from the store (removed, or its build never finished)"]
        else:
            causes = diff(prev.get("components") or {}, k.components, params_prefix(plan, name)) or ["key changed"]
        out[name] = {"state": "stale", "key": k.key, "causes": causes}
    return out


def summary(causes: list[str]) -> str:
    """Every direct cause on one line (the ``running`` and ``stale`` lines), as ``--explain`` lists them."""
    return "; ".join(causes)


def chain(report: dict[str, dict[str, Any]], plan: Plan, name: str, depth: int = 0, seen: set[str] | None = None) -> list[str]:
    """The whole chain of causes of ``name``, following stale upstream stages (for ``--explain``)."""
    seen = seen if seen is not None else set()
    lines: list[str] = []
    if name in seen:
        return lines
    seen.add(name)
    for c in report[name]["causes"]:
        lines.append("  " * depth + "- " + c)
    for u in plan.instances[name].upstream:
        if u in report and report[u]["state"] == "stale" and u not in seen:
            lines.append("  " * depth + f"  because {u} is stale:")
            lines.extend(chain(report, plan, u, depth + 2, seen))
    return lines
