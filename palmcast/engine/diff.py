"""``palmcast diff A B``: what differs between two runs (parameters, metrics, success rates).

A side is a run record (an id, a unique id prefix, or a run's name: its newest
successful run), a profile (its plan as the store holds it now), or ``--set``
expressions against the profile (``train.train.epochs=2,train.model.beta=0.05``:
the profile's plan with those overrides, as the store holds it). Metrics are
compared only for stages whose keys differ (the same key is the same artifact);
a success-rate pair ``X.successes``/``X.trials`` is shown with its Wilson 95%
interval and whether the two intervals overlap. Where both sides also record
``X.outcomes`` (each trial's 0/1) under the same ``X.scenes`` digest, they ran the same
scenes, and the pair is tested trial by trial (exact two-sided McNemar).
"""

from __future__ import annotations

import json
import math
import re
from typing import TYPE_CHECKING, Any

from palmcast.engine.errors import StoreError, UsageError
from palmcast.engine.runs import fmt_value, is_rate, known_names, rates, resolve_name

if TYPE_CHECKING:
    from palmcast.engine.project import Project

Z95 = 1.959963984540054
_SPLIT = re.compile(r",(?=\s*[A-Za-z_][A-Za-z0-9_.-]*=)")
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*(\.[A-Za-z_][A-Za-z0-9_-]*)*=")  # KEY=VALUE, not a run name


def wilson(k: int, n: int) -> tuple[float, float]:
    """Wilson score 95% interval of k successes in n trials (the whole [0, 1] when n is 0)."""
    if n <= 0:
        return 0.0, 1.0
    p, z2 = k / n, Z95 * Z95
    denom = 1 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = Z95 / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def mcnemar_two_sided(a_only: int, b_only: int) -> float:
    """Exact two-sided McNemar p: 2·P(X ≤ min) for X ~ Binomial(a_only + b_only, 1/2), at most 1.

    The study's ``palmcast.trials.stats.mcnemar_exact`` is its twin; the engine may not import the
    study, so a test holds the two equal."""
    d = a_only + b_only
    if d == 0:
        return 1.0
    tail = sum(math.comb(d, i) for i in range(min(a_only, b_only) + 1))
    return min(1.0, 2 * tail / 2**d)


def paired(ma: dict[str, Any], mb: dict[str, Any], cell: str) -> dict[str, Any] | None:
    """``{a_only, b_only, p}`` for a rate both sides ran on the same scenes, else None."""
    pre = f"{cell}." if cell else ""
    oa, ob = ma.get(pre + "outcomes"), mb.get(pre + "outcomes")
    sa, sb = ma.get(pre + "scenes"), mb.get(pre + "scenes")
    if not (isinstance(oa, str) and isinstance(ob, str) and sa is not None and sa == sb and len(oa) == len(ob)):
        return None
    a_only = sum(x == "1" and y != "1" for x, y in zip(oa, ob, strict=True))
    b_only = sum(y == "1" and x != "1" for x, y in zip(oa, ob, strict=True))
    return {"a_only": a_only, "b_only": b_only, "p": mcnemar_two_sided(a_only, b_only)}


def _part_of_rate(metrics: dict[str, Any], name: str) -> bool:
    """``X.successes``, ``X.trials``, ``X.outcomes`` or ``X.scenes`` of a success rate: shown
    through the rate, not as metrics."""
    return any(name.endswith(suffix) and is_rate(metrics, name[: -len(suffix)] + "successes")
               for suffix in ("successes", "trials", "outcomes", "scenes"))


def _leaves(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict) and d:
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_leaves(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: d} if prefix else {}


def _from_plan(project: Project, profile: str | None, sets: list[str], label: str) -> dict[str, Any]:
    plan = project.plan(profile, sets)
    keyed = project.keymaker.keys(plan)
    stages = {}
    for n, k in keyed.items():
        built = project.store.complete(k.key)
        stages[n] = {"key": k.key, "metrics": project.store.manifest(k.key).get("metrics", {}) if built else {},
                     "built": built}
    return {"label": label, "profile": plan.profile, "params": plan.params, "stages": stages, "kind": "plan",
            "sets": [s.split("=", 1) for s in sets]}


def side(project: Project, ref: str, profile: str | None) -> dict[str, Any]:
    """One side of a diff (see the module docstring); ``profile``: the one ``KEY=VALUE`` is set against."""
    if ref in project.spec.profiles:
        return _from_plan(project, ref, [], ref)
    rec, note = resolve_name(project.root, ref)  # a run's name may hold '=' (smoke+k=2): records first
    if rec is None and "=" in ref and all(_KEY.match(s.strip()) for s in _SPLIT.split(ref)):
        return _from_plan(project, profile, [s.strip() for s in _SPLIT.split(ref)], ref)
    if rec is None:
        from palmcast.engine.spec import suggest

        raise UsageError(f"diff: '{ref}' is no run id, run name, profile or KEY=VALUE expression"
                         + suggest(ref, set(project.spec.profiles) | known_names(project.root))
                         + "; `palmcast runs` lists the runs")
    params = rec.get("params")
    if params is None:  # a record from before params were recorded: its profile's plan plus its overrides
        params = project.plan(rec.get("profile"), dict(rec.get("overrides") or {})).params
    label = rec["id"] + (f" ({rec['name']})" if rec.get("name") else "")
    return {"label": label, "profile": rec.get("profile"), "params": params, "note": note, "kind": "run",
            "stages": {n: {"key": s.get("key"), "metrics": s.get("metrics", {}), "built": "metrics" in s}
                       for n, s in rec.get("stages", {}).items()}}


def sides(project: Project, a: str, b: str, profile: str | None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Both sides. A ``KEY=VALUE`` side is set against ``profile``, else against the other side's
    profile (``diff tiny train.train.epochs=2`` compares within tiny), else the default profile."""
    def expr(ref: str) -> bool:
        return (ref not in project.spec.profiles and "=" in ref and resolve_name(project.root, ref)[0] is None
                and all(_KEY.match(x.strip()) for x in _SPLIT.split(ref)))

    if profile is not None or not (expr(a) or expr(b)) or (expr(a) and expr(b)):
        return side(project, a, profile), side(project, b, profile)
    if expr(b):
        sa = side(project, a, profile)
        return sa, side(project, b, sa["profile"])
    sb = side(project, b, profile)
    return side(project, a, sb["profile"]), sb


def check_comparable(a: dict[str, Any], b: dict[str, Any]) -> None:
    """A plan side (a profile, ``KEY=VALUE``) none of whose stages that differ from the other side's is in
    the store was never built: nothing to compare, so one line naming it and the command that builds it."""
    for tag, s, o in (("A", a, b), ("B", b, a)):
        differ = {n: v for n, v in s["stages"].items() if v["key"] != o["stages"].get(n, {}).get("key")}
        if s.get("kind") == "plan" and differ and not any(v["built"] for v in differ.values()):
            how = f"palmcast run --profile {s['profile']}" + "".join(f" --set {k}={v}" for k, v in s.get("sets", []))
            raise StoreError(f"diff: {tag} = {s['label']} was never built: none of the {len(differ)} stages that differ "
                             f"from {'B' if tag == 'A' else 'A'} is in the store (build them with `{how}`, or name a run "
                             "from `palmcast runs`)")


def compare(a: dict[str, Any], b: dict[str, Any], everything: bool = False) -> dict[str, Any]:
    """Parameters that differ, metrics of stages whose keys differ (with deltas), success rates."""
    pa, pb = _leaves(a["params"]), _leaves(b["params"])
    params = [{"parameter": p, "a": pa.get(p), "b": pb.get(p)} for p in sorted(set(pa) | set(pb))
              if pa.get(p, KeyError) != pb.get(p, KeyError)]
    metrics, cells = [], []
    for stage in [*a["stages"], *(s for s in b["stages"] if s not in a["stages"])]:
        sa, sb = a["stages"].get(stage, {}), b["stages"].get(stage, {})
        if sa.get("key") == sb.get("key") and not everything:
            continue
        ma, mb = sa.get("metrics", {}), sb.get("metrics", {})
        ra, rb = rates(ma), rates(mb)
        shown = {m for mm in (ma, mb) for m in mm if _part_of_rate(mm, m)}
        for m in sorted(set(ma) | set(mb)):
            if m in shown:
                continue
            va, vb = ma.get(m), mb.get(m)
            if va == vb and not everything:
                continue
            num = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (va, vb))
            metrics.append({"stage": stage, "metric": m, "a": va, "b": vb, "delta": (vb - va) if num else None})
        for cell in sorted(set(ra) | set(rb)):
            ka, kb = ra.get(cell), rb.get(cell)
            if ka == kb and not everything:
                continue
            ia, ib = (wilson(*ka) if ka else None), (wilson(*kb) if kb else None)
            overlap = None if ia is None or ib is None else not (ia[0] > ib[1] or ib[0] > ia[1])
            cells.append({"stage": stage, "cell": cell or "all", "a": list(ka) if ka else None, "b": list(kb) if kb else None,
                          "a_interval": ia, "b_interval": ib, "overlap": overlap, "paired": paired(ma, mb, cell)})
    notes = [n for n in (a.get("note"), b.get("note")) if n]
    for tag, s in (("A", a), ("B", b)):
        missing = [n for n, v in s["stages"].items() if not v["built"]]
        if s.get("kind") == "plan" and missing:
            notes.append(f"{tag} = {s['label']}: {len(missing)} of {len(s['stages'])} stages not built "
                         f"({', '.join(missing[:4])}{', ...' if len(missing) > 4 else ''}): their metrics show as –")
    return {"a": a["label"], "b": b["label"], "params": params, "metrics": metrics, "rates": cells, "notes": notes}


def _v(v: Any) -> str:
    return "–" if v is None else (json.dumps(v) if isinstance(v, list | dict | bool) else fmt_value(v))


def _rate(kn: list[int] | None, iv: tuple[float, float] | None) -> str:
    return "–" if kn is None or iv is None else f"{kn[0]}/{kn[1]} [{iv[0]:.2f}, {iv[1]:.2f}]"


def _paired(t: dict[str, Any] | None) -> str:
    return "–" if t is None else f"{t['a_only']} / {t['b_only']}, p = {t['p']:.2g}"


def markdown(d: dict[str, Any]) -> str:
    """The comparison as Markdown: three tables (empty ones say so)."""
    out = [f"# diff: A = {d['a']}, B = {d['b']}", "", "## Parameters", ""]
    if d["params"]:
        out += ["| parameter | A | B |", "|---|---|---|"]
        out += [f"| {p['parameter']} | {_v(p['a'])} | {_v(p['b'])} |" for p in d["params"]]
    else:
        out.append("No parameter differs.")
    out += ["", "## Metrics (stages whose keys differ)", ""]
    if d["metrics"]:
        out += ["| stage | metric | A | B | B − A |", "|---|---|---|---|---|"]
        out += [f"| {m['stage']} | {m['metric']} | {_v(m['a'])} | {_v(m['b'])} | {_v(m['delta'])} |" for m in d["metrics"]]
    else:
        out.append("No metric differs.")
    out += ["", "## Success rates (Wilson 95% intervals)", ""]
    if d["rates"]:
        out += ["Same scenes: trials where only A / only B succeeded, and the exact two-sided McNemar p "
                "(– where the two did not run the same scenes).", "",
                "| stage | cell | A | B | overlap | same scenes: A only / B only, p |", "|---|---|---|---|---|---|"]
        out += [f"| {c['stage']} | {c['cell']} | {_rate(c['a'], c['a_interval'])} | {_rate(c['b'], c['b_interval'])} | "
                f"{'–' if c['overlap'] is None else ('yes' if c['overlap'] else 'NO')} | {_paired(c.get('paired'))} |"
                for c in d["rates"]]
    else:
        out.append("No success rate differs.")
    return "\n".join(out)
