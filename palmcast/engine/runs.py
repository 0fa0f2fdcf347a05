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


_PLAIN = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*")
_YAML_WORDS = {"true", "false", "yes", "no", "on", "off", "y", "n", "null", "~"}


def _value_text(v: Any) -> str:
    """A value as it appears in a name: a plain string as is, anything else as JSON (so a string that
    reads as another type, ``"2"`` or ``"true"``, is quoted, which no name admits: the digest form)."""
    if isinstance(v, str) and _PLAIN.fullmatch(v) and v.lower() not in _YAML_WORDS:
        return v
    return json.dumps(v, separators=(",", ":"))


def short_key(key: str, leaves: set[str]) -> str | None:
    """The shortest dotted tail of ``key`` that ends no other parameter path in ``leaves``
    (``train.train.epochs`` -> ``epochs`` when no other path ends in ``epochs``; ``train.train.seed``
    -> ``train.seed`` beside ``calibrate.seed``); None when ``key`` is not in ``leaves`` and is itself
    a tail of one of them (it could be read as that parameter's short form)."""
    if key not in leaves:
        return None if any(p == key or p.endswith("." + key) for p in leaves) else key
    parts = key.split(".")
    for i in range(len(parts) - 1, -1, -1):
        tail = ".".join(parts[i:])
        if not any(p != key and (p == tail or p.endswith("." + tail)) for p in leaves):
            return tail
    return key


def derived_name(profile: str, overrides: dict[str, Any], leaves: set[str] | None = None) -> str:
    """The name of a run with ``--set`` overrides and no ``--name``: ``tiny+epochs=2+beta=0.05``.

    Each key is shortened to the shortest tail that no other parameter path of the profile
    (``leaves``) ends in, so two runs with different overrides never share a name
    (``calibrate.seed=1`` and ``train.train.seed=1`` are ``tiny+calibrate.seed=1`` and
    ``tiny+train.seed=1``). A value that is no plain word or number, or a key that could be read as
    another's short form, gives ``tiny+set-<digest of the overrides>``. Without ``leaves`` a key is
    shortened to its last component where no other override shares it."""
    if leaves is None:
        lasts = [k.rpartition(".")[2] for k in overrides]
        shorts: dict[str, str | None] = {k: k.rpartition(".")[2] if lasts.count(k.rpartition(".")[2]) == 1 else k
                                         for k in overrides}
    else:
        shorts = {k: short_key(k, leaves) for k in overrides}
    texts = {k: _value_text(v) for k, v in overrides.items()}
    clean = all(s is not None for s in shorts.values()) and not any(c in t for t in texts.values() for c in "+=,")
    name = "+".join([profile, *(f"{shorts[k]}={texts[k]}" for k in sorted(overrides))])
    if clean and NAME_RE.match(name):
        return name
    blob = json.dumps(sorted(overrides.items()), sort_keys=True, default=str).encode()
    return f"{profile}+set-{digest_bytes(blob)[:8]}"


def param_leaves(params: Any, prefix: str = "") -> set[str]:
    """Every dotted path of ``params`` that holds a value, not a mapping (what ``--set`` can set)."""
    if not isinstance(params, dict) or not params:
        return {prefix} if prefix else set()
    out: set[str] = set()
    for k, v in params.items():
        out |= param_leaves(v, f"{prefix}.{k}" if prefix else str(k))
    return out


def same_settings(rec: dict[str, Any], profile: str, overrides: dict[str, Any]) -> bool:
    """Whether a run record ran ``profile`` with exactly these overrides."""
    return (rec.get("profile") == profile
            and json.dumps(rec.get("overrides") or {}, sort_keys=True) == json.dumps(overrides, sort_keys=True))


def check_unclaimed(root: Path, name: str, profile: str, overrides: dict[str, Any], explicit: bool) -> None:
    """Refuse to publish under a name whose current run (``artifacts/latest/<name>.json`` exists)
    ran other settings: one name, one set of settings, so its results are never overwritten or
    collected by gc without a word."""
    if not (root / "artifacts" / "latest" / f"{name}.json").exists():
        return
    rec = next((r for r in load_records(root) if r.get("name") == name), None)
    if rec is None or same_settings(rec, profile, overrides):
        return
    ov = ",".join(f"{k}={_value_text(v)}" for k, v in sorted((rec.get("overrides") or {}).items())) or "no --set"
    opt = "--name " if explicit else "run name "
    raise UsageError(f"{opt}{name}: already holds run {rec['id']} of profile '{rec.get('profile')}' with other settings "
                     f"({ov}); choose another --name, or drop the old one first: palmcast gc --forget '{name}'")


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
    return resolve_name(root, ref)[0]


def resolve_name(root: Path, ref: str) -> tuple[dict[str, Any] | None, str | None]:
    """(the run ``ref`` means, a note saying which run it resolved to when several match, or None).

    ``ref`` is a run id, a unique id prefix or a run name (its newest successful run)."""
    records = load_records(root)
    exact = [r for r in records if r["id"] == ref]
    if exact:
        return exact[0], None
    named_all = [r for r in records if r.get("name") == ref]
    named = [r for r in named_all if r.get("status") == "ok"]
    if named:
        if len(named_all) == 1:
            return named[0], None
        return named[0], (f"'{ref}' names {len(named_all)} runs; using the newest successful one, {named[0]['id']} "
                          f"(started {(named[0].get('started') or '?')[:19]}); name another by its id")
    if named_all:
        raise UsageError(f"run '{ref}' has no successful run ({len(named_all)} recorded: "
                         + ", ".join(f"{r['id']} {r.get('status', '?')}" for r in named_all[:3]) + "); name one by its id")
    pre = [r for r in records if r["id"].startswith(ref)]
    if len(pre) > 1:
        raise UsageError(f"run '{ref}' is ambiguous: {len(pre)} run ids start with it ({pre[0]['id']}, {pre[1]['id']}, ...)")
    return (pre[0], None) if pre else (None, None)


def known_names(root: Path) -> set[str]:
    """Every run name in the records (for suggestions)."""
    return {r["name"] for r in load_records(root) if isinstance(r.get("name"), str)}


def resolved_names(every: list[dict[str, Any]], shown: list[dict[str, Any]]) -> list[str]:
    """For each name of the listed runs that several records share: which run it means (``diff NAME``)."""
    lines = []
    for name in sorted({r.get("name") for r in shown if r.get("name")}):
        same = [r for r in every if r.get("name") == name]
        ok = [r for r in same if r.get("status") == "ok"]
        if len(same) > 1:
            means = f"means {ok[0]['id']}, the newest successful one" if ok else "means no run (none succeeded)"
            lines.append(f"name {name}: {len(same)} runs; `palmcast diff {name} ...` {means}")
    return lines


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
