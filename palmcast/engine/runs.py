"""Run records (``runs/<id>.json``) as a history: names, lookup, metrics, the ``palmcast runs`` table.

A run with ``--set`` overrides (or ``--name``) is a *named run*: it publishes
under its name (``artifacts/latest/<name>``, ``{profile}`` in publish paths), so
the profile's own ``latest`` and reports always mean the profile's settings. A
run with overrides and no ``--name`` is named after them (``tiny+epochs=2``).

A metric pair ``X.successes`` / ``X.trials`` (or ``successes`` / ``trials``) is a
success rate: ``runs`` prints it as k/n and ``diff`` adds Wilson intervals.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from palmcast.engine.errors import SpecError, UsageError
from palmcast.engine.hashing import digest_bytes
from palmcast.engine.jsonio import read_file

if TYPE_CHECKING:
    from palmcast.engine.spec import Spec

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.,=+-]{0,119}$")


def check_name(spec: Spec, name: str) -> None:
    """A run name is a file name (letters, digits, ``_.,=+-``) and not a profile's name."""
    if not NAME_RE.match(name):
        raise SpecError(f"--name {name!r}: use letters, digits and _.,=+- (at most 120, starting with a letter or digit)")
    if name in spec.profiles:
        raise SpecError(f"--name {name}: '{name}' is a profile; a named run must not publish over a profile's results")


def derived_name(profile: str, overrides: dict[str, Any]) -> str:
    """``tiny+epochs=2+beta=0.05`` (each key's last component, or the full key where two share it)."""
    lasts = [k.rpartition(".")[2] for k in overrides]
    parts = []
    for k, v in sorted(overrides.items()):
        short = k.rpartition(".")[2]
        text = json.dumps(v, separators=(",", ":")) if not isinstance(v, str) else v
        parts.append(f"{short if lasts.count(short) == 1 else k}={text}")
    name = "+".join([profile, *parts])
    if NAME_RE.match(name):
        return name
    blob = json.dumps(sorted(overrides.items()), sort_keys=True, default=str).encode()
    return f"{profile}+set-{digest_bytes(blob)[:8]}"


def is_rate(metrics: dict[str, Any], name: str) -> bool:
    """Whether ``name`` ends a success-rate pair (``X.successes`` with an ``X.trials`` beside it)."""
    return name.endswith("successes") and name[: -len("successes")] + "trials" in metrics


def rates(metrics: dict[str, Any]) -> dict[str, tuple[int, int]]:
    """``{X: (k, n)}`` for every success-rate pair (``X`` is '' for a bare successes/trials pair)."""
    out = {}
    for m, v in metrics.items():
        if is_rate(metrics, m):
            n = metrics[m[: -len("successes")] + "trials"]
            if isinstance(v, int) and isinstance(n, int) and not isinstance(v, bool):
                out[m[: -len("successes")].rstrip(".")] = (v, n)
    return out


def headline(plan_sinks: list[str], stages: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The metrics of the run's last stages (those no other stage of the run reads)."""
    return {s: stages[s].get("metrics", {}) for s in plan_sinks if stages.get(s, {}).get("metrics")}


def load_records(root: Path) -> list[dict[str, Any]]:
    """Every readable run record, newest first."""
    out = []
    for p in sorted((root / "runs").glob("*.json"), reverse=True):
        try:
            rec = read_file(p)
        except (OSError, ValueError) as e:
            from palmcast.engine.jsonio import warn

            warn(p, f"unreadable run record skipped ({e}); nothing else reads it")
            continue
        if isinstance(rec, dict) and isinstance(rec.get("id"), str):
            out.append(rec)
    return out


def find_record(root: Path, ref: str) -> dict[str, Any] | None:
    """A run by id (or a unique id prefix) or by name (its newest successful run); None if neither."""
    records = load_records(root)
    exact = [r for r in records if r["id"] == ref]
    if exact:
        return exact[0]
    named = [r for r in records if r.get("name") == ref and r.get("status") == "ok"]
    if named:
        return named[0]
    pre = [r for r in records if r["id"].startswith(ref)]
    if len(pre) > 1:
        raise UsageError(f"run '{ref}' is ambiguous: {len(pre)} run ids start with it ({pre[0]['id']}, {pre[1]['id']}, ...)")
    return pre[0] if pre else None


def fmt_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def headline_text(rec: dict[str, Any], limit: int = 8) -> str:
    """``report: goal 41/120, ..., uncond 46/100`` (success rates, totals before cells; else a few numbers)."""
    parts = []
    for stage, m in (rec.get("headline") or {}).items():
        rs = rates(m)
        items = [f"{x or 'all'} {k}/{n}" for x, (k, n) in sorted(rs.items(), key=lambda e: (e[0].count(".") + bool(e[0]), e[0]))]
        pair_keys = {f"{x}.successes" if x else "successes" for x in rs} | {f"{x}.trials" if x else "trials" for x in rs}
        if not items:
            items = [f"{k}={fmt_value(v)}" for k, v in m.items() if k not in pair_keys and isinstance(v, int | float)]
        more = len(items) - limit
        parts.append(f"{stage}: " + ", ".join(items[:limit]) + (f", +{more} more" if more > 0 else ""))
    return "; ".join(parts)


def runs_table(records: list[dict[str, Any]]) -> str:
    """One line per run, newest first: time, profile, name, overrides, status, headline metrics."""
    lines = []
    for r in records:
        ov = ",".join(f"{k}={json.dumps(v) if not isinstance(v, str) else v}" for k, v in (r.get("overrides") or {}).items())
        lines.append("  ".join([
            r["id"], (r.get("started") or "")[:19].replace("T", " "), r.get("profile", "?"), r.get("name") or "-",
            ov or "-", r.get("status", "?"), headline_text(r) or "-",
        ]))
    return "\n".join(lines)


def record_facts(store: Any, plan: Any, keyed: dict[str, Any], stages: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """What a run record adds to the runner's summary: each built or reused stage's metrics (into
    ``stages``), the run's name, its resolved params, the headline metrics and the platform."""
    from palmcast.engine.platform_info import package_builds, platform_info

    for name, a in stages.items():
        key = keyed[name].key
        if a.get("action") in ("built", "reused") and store.complete(key):
            try:
                a["metrics"] = store.metrics(key)
            except Exception:  # noqa: BLE001 - a corrupt manifest is verify's business, not the record's
                a["metrics"] = {}
    read = {u for k in keyed.values() for u in k.instance.upstream}
    sinks = [n for n in keyed if n not in read]
    return {
        "name": plan.name,
        "params": plan.params,
        "headline": headline(sinks, stages),
        "platform": {**platform_info(), "packages": package_builds([k.components for k in keyed.values()])},
    }
