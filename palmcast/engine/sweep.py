"""Sweeps: ``palmcast run --sweep KEY=V1,V2 [--sweep KEY2=...]`` runs the grid of named runs.

Each grid point is the profile with the ``--set`` overrides plus one value per
swept key, a named run ``<sweep>+<key>=<value>+...`` (``<sweep>`` is ``--name``,
default ``<profile>-sweep``). Every point is planned (and its parameters checked)
before any stage runs; then the points' units run as one graph (``schedule.py``:
a key several points share is built once, the points' own units side by side
under ``-j``) and each point is recorded and published under its own name.
Afterwards one comparison is written to ``reports/<sweep>/sweep.md`` and
``sweep.json``: the headline metrics of every point; swept keys whose last
component ends in ``seed`` are replicates, so each combination of the other keys
gets, per success rate and per number, its value per seed, the mean and the range.
"""

from __future__ import annotations

import itertools
import json
import os
import re
from pathlib import Path
from statistics import mean
from typing import TYPE_CHECKING, Any

from palmcast.engine.errors import SpecError
from palmcast.engine.resolve import parse_override
from palmcast.engine.runs import derived_name, fmt_value, param_leaves, rates

if TYPE_CHECKING:
    from palmcast.engine.project import Project
    from palmcast.engine.spec import Plan

MAX_SWEEP_POINTS = 10_000  # three axes of 100 values planned a million points, with no end in sight
_COMMA = re.compile(r",(?![^\[]*\])")  # a comma outside [...]: lists stay one value


def parse_axes(sweeps: list[str]) -> list[tuple[str, list[Any]]]:
    """``["train.train.seed=0,1,2"]`` -> ``[("train.train.seed", [0, 1, 2])]`` (YAML scalars or flow lists)."""
    axes: list[tuple[str, list[Any]]] = []
    for text in sweeps:
        key, sep, values = text.partition("=")
        parts = [v.strip() for v in _COMMA.split(values)] if sep else []
        if not sep or not values.strip() or any(not p for p in parts):
            raise SpecError(f"--sweep {text!r}: expected KEY=V1,V2,... e.g. --sweep train.train.seed=0,1,2")
        vals = [parse_override(f"{key}={p}")[1] for p in parts]
        if any(k == key for k, _ in axes):
            raise SpecError(f"--sweep {key}: given twice; list every value in one --sweep")
        if len({json.dumps(v, sort_keys=True) for v in vals}) != len(vals):
            raise SpecError(f"--sweep {text!r}: a value is listed twice")
        axes.append((key, vals))
    return axes


def replicates(axes: list[tuple[str, list[Any]]]) -> list[str]:
    """Swept keys that are replicates (their last component ends in ``seed``): averaged over, not compared."""
    return [k for k, _ in axes if k.rpartition(".")[2].endswith("seed")]


def plan_points(project: Project, profile: str | None, sets: list[str], sweeps: list[str], name: str | None) -> tuple[str, list[Plan]]:
    """The sweep's name and one plan per grid point, all resolved and checked before anything runs."""
    axes = parse_axes(sweeps)
    base = dict(parse_override(s) for s in sets)
    clash = [k for k, _ in axes if k in base]
    if clash:
        raise SpecError(f"--sweep {clash[0]}: also given with --set; sweep it or set it, not both")
    base_plan = project.plan(profile, base)
    leaves = param_leaves(base_plan.params)
    # a --set beside the sweep is part of every point's name (tiny-sweep+epochs=2+train.seed=0), so two
    # sweeps with other settings never share point names
    prefix = name or (derived_name(f"{base_plan.profile}-sweep", base, leaves) if base else f"{base_plan.profile}-sweep")
    points = 1
    for _, v in axes:
        points *= len(v)
    if points > MAX_SWEEP_POINTS:
        raise SpecError(f"--sweep: {' x '.join(str(len(v)) for _, v in axes)} = {points} grid points; "
                        f"at most {MAX_SWEEP_POINTS} (as a foreach or shards); sweep fewer values or split it into several sweeps")
    plans = []
    for values in itertools.product(*(v for _, v in axes)):
        point = dict(zip((k for k, _ in axes), values, strict=True))
        try:
            plans.append(project.plan(profile, {**base, **point}, derived_name(prefix, point, leaves)))
        except SpecError as e:  # the swept key is wrong: name --sweep, not --set
            msg = str(e)
            for k in point:
                if msg.startswith(f"--set {k}:"):
                    raise SpecError("--sweep" + msg[len("--set"):]) from None
            raise
    return prefix, plans


def _summary(values: list[float]) -> dict[str, float]:
    return {"mean": mean(values), "min": min(values), "max": max(values)}


def _rate_summary(values: list[list[int]]) -> dict[str, Any]:
    """Mean and range of k (``mean``/``min``/``max``) and of k/n (``rate_*``; the mean pools k and n)."""
    ks, ns = [k for k, _ in values], [n for _, n in values]
    fr = [k / n if n else 0.0 for k, n in values]
    return {**_summary(ks), "n": ns[0] if len(set(ns)) == 1 else None,
            "rate_mean": sum(ks) / sum(ns) if sum(ns) else 0.0, "rate_min": min(fr), "rate_max": max(fr)}


def comparison(prefix: str, axes: list[tuple[str, list[Any]]], plans: list[Plan], records: list[dict[str, Any] | None]) -> dict[str, Any]:
    """Headline metrics per point, grouped by the non-seed swept keys, with mean and range across seeds."""
    reps = replicates(axes)
    swept = [k for k, _ in axes]
    points, groups = [], {}
    for plan, rec in zip(plans, records, strict=True):
        point = {k: plan.overrides[k] for k in swept}
        head = (rec or {}).get("headline") or {}
        points.append({"name": plan.name, "run": (rec or {}).get("id"), "status": (rec or {}).get("status", "not run"),
                       "params": point, "headline": head})
        gkey = json.dumps({k: v for k, v in point.items() if k not in reps}, sort_keys=True)
        groups.setdefault(gkey, []).append(points[-1])
    out_groups = []
    for gkey, members in groups.items():
        ok = [m for m in members if m["status"] == "ok"]
        metrics: dict[str, Any] = {}
        for m in ok:
            for stage, ms in m["headline"].items():
                rs = rates(ms)
                for cell, (k, n) in rs.items():
                    metrics.setdefault(f"{stage}: {cell or 'all'} (k/n)", {"kind": "rate", "values": []})["values"].append([k, n])
                pair = {f"{c}.{x}" if c else x for c in rs for x in ("successes", "trials")}
                for name, v in ms.items():
                    if name not in pair and isinstance(v, int | float) and not isinstance(v, bool):
                        metrics.setdefault(f"{stage}: {name}", {"kind": "number", "values": []})["values"].append(v)
        for e in metrics.values():
            e.update(_rate_summary(e["values"]) if e["kind"] == "rate" else _summary(e["values"]))
        out_groups.append({"params": json.loads(gkey), "points": [m["name"] for m in members],
                           "replicates": [{k: m["params"][k] for k in reps} for m in ok], "metrics": metrics})
    return {"sweep": prefix, "profile": plans[0].profile if plans else None, "axes": dict(axes), "replicates": reps,
            "points": points, "groups": out_groups}


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def _rate_cells(e: dict[str, Any]) -> tuple[str, str]:
    """Mean and min–max of a rate across the points: ``5/10 (50.0%)``, ``4/10–6/10 (40.0–60.0%)``."""
    pcts = f"{_pct(e['rate_min']).removesuffix('%')}–{_pct(e['rate_max'])}"
    if e["n"] is not None:
        n = e["n"]
        return f"{fmt_value(float(e['mean']))}/{n} ({_pct(e['rate_mean'])})", f"{e['min']}/{n}–{e['max']}/{n} ({pcts})"
    k, n = sum(v[0] for v in e["values"]), sum(v[1] for v in e["values"])
    return f"{k}/{n} pooled ({_pct(e['rate_mean'])})", pcts


def markdown(c: dict[str, Any]) -> str:
    """The comparison as Markdown: per combination of the non-seed keys, a table of the success
    rates (each stage's cells: the report's are its methods) and one of the other numbers, each
    with its value per seed, the mean and the range."""
    out = [f"# Sweep {c['sweep']} (profile {c['profile']})", ""]
    out.append("Swept: " + "; ".join(f"`{k}` = {', '.join(fmt_value(v) for v in vs)}" for k, vs in c["axes"].items()) + ".")
    if c["replicates"]:
        out.append(f"Replicates (mean and range across them): {', '.join('`' + r + '`' for r in c['replicates'])}. "
                   "One seed is one draw: compare settings by their range, not by one run.")
    out += ["", "| point | run | status |", "|---|---|---|"]
    out += [f"| {p['name']} | {p['run'] or '–'} | {p['status']} |" for p in c["points"]]
    for g in c["groups"]:
        title = ", ".join(f"{k} = {fmt_value(v)}" for k, v in g["params"].items()) or "all points"
        cols = [", ".join(f"{k.rpartition('.')[2]}={fmt_value(v)}" for k, v in r.items()) or "value" for r in g["replicates"]]
        ok = f"{len(g['replicates'])} of {len(g['points'])} points ok"
        out += ["", f"## {title}", "", f"{ok}; a rate's mean pools its successes over the points' trials."]
        head = " | ".join(cols) + " | mean | min–max |"
        for kind, label in (("rate", "success rate (k/n)"), ("number", "metric")):
            rows = sorted((n, e) for n, e in g["metrics"].items() if e["kind"] == kind)
            if not rows:
                continue
            out += ["", f"| {label} | {head}", "|---" * (len(cols) + 3) + "|"]
            for name, e in rows:
                if kind == "rate":
                    cells = [f"{v[0]}/{v[1]}" for v in e["values"]]
                    avg, rng = _rate_cells(e)
                    name = name.removesuffix(" (k/n)")
                else:
                    cells = [fmt_value(v) for v in e["values"]]
                    avg, rng = f"{e['mean']:.4g}", f"{fmt_value(e['min'])}–{fmt_value(e['max'])}"
                out.append(f"| {name} | " + " | ".join(cells) + f" | {avg} | {rng} |")
    return "\n".join(out) + "\n"


def write_comparison(root: Path, c: dict[str, Any]) -> Path:
    """``reports/<sweep>/sweep.md`` and ``sweep.json`` (each replaced atomically); returns the directory."""
    d = root / "reports" / c["sweep"]
    d.mkdir(parents=True, exist_ok=True)
    for name, text in (("sweep.json", json.dumps(c, indent=1, sort_keys=True) + "\n"), ("sweep.md", markdown(c))):
        tmp = d / f".{name}.{os.getpid()}.tmp"
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, d / name)
    return d
