"""Resolve a validated spec for one profile: params, bindings, variants, references, order.

``resolve`` applies the profile's ``extends`` chain (params deep-merged, input
bindings overridden) and ``--set`` overrides, expands ``foreach`` variants,
checks every reference and orders the instances topologically; ``select``
picks instances by name or glob plus everything upstream. Every problem is a
``SpecError`` of one line naming the file, line and key.
"""

from __future__ import annotations

import posixpath
import re
from typing import Any

from palmcast.engine.errors import SpecError
from palmcast.engine.paths import (
    DEFAULT_PUBLISH_ROOTS,
    path_problem,
    publish_problem,
    publish_root_problem,
)
from palmcast.engine.spec import (
    BIND_RE,
    MAX_INSTANCES,
    MAX_SHARDS,
    REF_RE,
    InputRef,
    Instance,
    Plan,
    Spec,
    suggest,
)

_TEMPLATE = re.compile(r"\{([^{}]*)\}")


def _copy(v: Any) -> Any:
    """A deep copy of a tree of plain values (what YAML and JSON give; cheaper than importing ``copy``)."""
    if isinstance(v, dict):
        return {k: _copy(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_copy(x) for x in v]
    return v


def deep_merge(base: Any, over: Any) -> Any:
    """``over`` merged into a copy of ``base`` (dicts recursively, anything else replaced)."""
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = deep_merge(base[k], v) if k in base else _copy(v)
        return out
    return _copy(over)


def _leaf_paths(d: Any, prefix: str = "") -> list[str]:
    if not isinstance(d, dict):
        return [prefix] if prefix else []
    out = [prefix] if prefix else []
    for k, v in d.items():
        out.extend(_leaf_paths(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def get_path(params: dict[str, Any], dotted: str) -> tuple[bool, Any]:
    cur: Any = params
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return False, None
        cur = cur[part]
    return True, cur


MAX_SET_CHARS = 10_000  # a --set value: longer is a mistake, not a parameter
MAX_SET_DEPTH = 8  # brackets and braces: 5,000 '[' raised RecursionError in the YAML parser
MAX_SET_DIGITS = 100  # a run of digits: 5,000 hit Python's integer-conversion limit (ValueError)
_DIGITS = re.compile(rf"\d{{{MAX_SET_DIGITS + 1},}}")


def override_value_problem(value: str) -> str | None:
    """Why a ``--set`` (or ``--sweep``) value is refused before YAML reads it (None: it is not)."""
    if len(value) > MAX_SET_CHARS:
        return f"the value is {len(value)} characters long; at most {MAX_SET_CHARS}"
    depth = top = 0
    for ch in value:
        if ch in "[{":
            depth += 1
            top = max(top, depth)
            if top > MAX_SET_DEPTH:
                return f"the value nests brackets more than {MAX_SET_DEPTH} deep"
        elif ch in "]}":
            depth -= 1
    m = _DIGITS.search(value)
    if m:
        return f"the value holds a number of {len(m[0])} digits; at most {MAX_SET_DIGITS}"
    return None


def parse_override(text: str) -> tuple[str, Any]:
    """``a.b=value`` -> ("a.b", the YAML scalar, or flow list of scalars such as [256, 448], of value)."""
    key, sep, value = text.partition("=")
    if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_-]*(\.[A-Za-z_][A-Za-z0-9_-]*)*", key):
        raise SpecError(f"--set {text!r}: expected KEY=VALUE with a dotted parameter path, e.g. --set train.lr=0.001")
    problem = override_value_problem(value)
    if problem:
        raise SpecError(f"--set {key}: {problem}")
    import yaml

    try:
        v = yaml.safe_load(value) if value.strip() else ""
    except (yaml.YAMLError, ValueError, RecursionError):
        raise SpecError(f"--set {text!r}: the value is not a YAML scalar") from None
    if isinstance(v, dict) or (isinstance(v, list) and any(isinstance(x, dict | list) for x in v)):
        raise SpecError(f"--set {text!r}: the value must be a scalar (number, string, bool, null) or a list of "
                        "scalars such as [256, 448]; set a mapping's keys one by one")
    return key, v


def profile_chain(spec: Spec, name: str) -> list[str]:
    if name not in spec.profiles:
        raise spec.error(("profiles",), f"unknown profile '{name}'" + suggest(name, set(spec.profiles)))
    chain = [name]
    while (parent := spec.profiles[chain[-1]].get("extends")) is not None:
        if parent not in spec.profiles:
            raise spec.error(("profiles", chain[-1], "extends"), f"unknown profile '{parent}'" + suggest(parent, set(spec.profiles)))
        if parent in chain:
            raise spec.error(("profiles", chain[-1], "extends"), "profile cycle: " + " -> ".join([*chain, parent]))
        chain.append(parent)
    return chain[::-1]


def resolve(spec: Spec, profile: str | None, overrides: list[str] | dict[str, Any] = (), run_name: str | None = None) -> Plan:
    """Apply profile and overrides; expand and check every stage instance.

    A plan with overrides is a named run (``run_name``, else one derived from the
    overrides): it publishes under its name, never over the profile's own results.
    """
    name = profile or spec.data.get("default_profile") or ("smoke" if "smoke" in spec.profiles else sorted(spec.profiles)[0])
    chain = profile_chain(spec, name)
    params: dict[str, Any] = {}
    bindings: dict[str, str | None] = {}
    for p in chain:
        params = deep_merge(params, spec.profiles[p]["params"])
        bindings.update(spec.profiles[p]["inputs"])
    ov: dict[str, Any] = dict(overrides) if isinstance(overrides, dict) else dict(parse_override(o) for o in overrides)
    bound_at = {k: f"{spec.path.name}:{spec.line('profiles', p, 'inputs', k)}: profiles.{p}.inputs.{k}"
                for p in chain for k in spec.profiles[p]["inputs"]}
    leaves = None if not ov else {p for p in _leaf_paths(params) if not isinstance(get_path(params, p)[1], dict)}
    for key, value in ov.items():
        found, current = get_path(params, key)
        if not found and _set_binding(spec, key, value):
            bindings[key] = value  # --set STAGE.INPUT=PATH: an external input bound for this run (docs/data.md)
            bound_at[key] = f"--set {key}"
            continue
        if not found:
            raise SpecError(f"--set {key}: profile '{name}' has no parameter '{key}'" + suggest(key, set(_leaf_paths(params))))
        if isinstance(current, dict):
            raise SpecError(f"--set {key}: '{key}' is a mapping in profile '{name}'; set its keys one by one "
                            f"(e.g. --set {key}.{next(iter(current), 'key')}=...)")
        if isinstance(value, list) and not isinstance(current, list | None):
            raise SpecError(f"--set {key}: '{key}' is a {type(current).__name__} in profile '{name}', not a list")
        parts = key.split(".")
        cur = params
        for p in parts[:-1]:
            cur = cur[p]
        cur[parts[-1]] = value
    if run_name is not None or ov:  # a named run (runs.py is not imported by a plain status)
        from palmcast.engine.runs import check_name, derived_name

        if run_name is not None:
            check_name(spec, run_name)
        run_name = run_name or derived_name(name, ov, leaves)
    plan = Plan(spec, name, params, ov, name=run_name)

    templates = {t: s for t, s in spec.stages.items() if s.get("profiles") is None or name in s["profiles"]}
    for t, s in spec.stages.items():
        for p in s.get("profiles") or []:
            if p not in spec.profiles:
                raise spec.error(("stages", t, "profiles"), f"unknown profile '{p}'" + suggest(p, set(spec.profiles)))
    variants: dict[str, dict[str, dict[str, Any]] | None] = {}
    for t, s in templates.items():
        fe = s.get("foreach")
        if isinstance(fe, str):
            other = spec.stages.get(fe)
            if other is None:
                raise spec.error(("stages", t, "foreach"), f"unknown stage '{fe}'" + suggest(fe, set(spec.stages)))
            fe = other.get("foreach")
            if not isinstance(fe, dict | list):
                raise spec.error(("stages", t, "foreach"), f"stage '{s['foreach']}' has no foreach list of its own to copy")
        if isinstance(fe, list):
            fe = {v: {} for v in fe}
        variants[t] = fe

    def instance_names(t: str) -> list[str]:
        v = variants[t]
        return [t] if v is None else [f"{t}[{x}]" for x in v]

    total = sum(len(variants[t] or (None,)) for t in templates)
    if total > MAX_INSTANCES:
        raise spec.error(("stages",), f"{total} stage instances after foreach expansion; at most {MAX_INSTANCES} are supported")
    all_names = {n for t in templates for n in instance_names(t)}
    used_bindings: set[str] = set()
    for t, s in templates.items():
        for variant, vparams in (variants[t] or {None: {}}).items():  # type: ignore[dict-item]
            iname = t if variant is None else f"{t}[{variant}]"
            inst = plan.instances[iname] = _instance(spec, plan, t, s, variant, vparams, bindings, used_bindings, templates, variants, all_names)
            for inp in s["inputs"]:
                for key in (f"{t}.{inp}", f"{t}[{variant}].{inp}"):
                    if key in bound_at and key in bindings and inp in inst.inputs:
                        inst.bound[inp] = bound_at[key]
    for b in bindings:
        if b not in used_bindings:
            m = BIND_RE.match(b)
            valid = sorted(f"{t}.{i}" for t, s in templates.items() for i in s["inputs"])
            if m is None or m["stage"] not in spec.stages or m["inp"] not in spec.stages[m["stage"]]["inputs"]:
                raise spec.error(("profiles", _binding_owner(spec, chain, b), "inputs", b), f"binds unknown input '{b}'" + suggest(b, set(valid)))
    plan.instances = _toposort(spec, plan.instances)
    _check_publish_roots(spec, plan)
    return plan


def publish_roots(spec: Spec) -> list[str]:
    return list(spec.data.get("publish_roots") or DEFAULT_PUBLISH_ROOTS)


def _check_publish_roots(spec: Spec, plan: Plan) -> None:
    """A publish root may not be where the plan's code, deps or data live."""
    if not any(i.publish for i in plan.instances.values()):
        return
    claimed: set[str] = set()
    for i in plan.instances.values():
        for p in (i.entry_file, *i.deps, *(r.path for r in i.inputs.values() if r.path)):
            if p and not p.startswith("/"):
                claimed.add(p.split("/")[0])
    for n, r in enumerate(publish_roots(spec)):
        problem = publish_root_problem(r, claimed)
        if problem:
            raise spec.error(("publish_roots", str(n)), problem)


def substitute(template: str, names: dict[str, str]) -> str | None:
    """``template`` with each ``{name}`` replaced from the closed set ``names``; None if it
    holds anything else in braces (an unknown name, a format spec, attribute access) or a
    stray brace. Unlike ``str.format`` this evaluates nothing and cannot be made to pad."""
    parts: list[str] = []
    pos = 0
    for m in _TEMPLATE.finditer(template):
        if m[1] not in names:
            return None
        parts.extend((template[pos:m.start()], names[m[1]]))
        pos = m.end()
    parts.append(template[pos:])
    if any("{" in p or "}" in p for p in parts[::2]):
        return None
    return "".join(parts)


def _set_binding(spec: Spec, key: str, value: Any) -> bool:
    """Whether ``--set key=value`` binds an external input (``clip.epic=/datasets/EPIC``): ``key`` is no
    parameter but ``STAGE.INPUT`` of a stage that declares that input; the value must be a path
    under ``data/`` or an absolute one (a dataset mounted elsewhere), never code or a stage output."""
    m = BIND_RE.match(key)
    if m is None or m["var"] is not None or m["stage"] not in spec.stages or m["inp"] not in spec.stages[m["stage"]]["inputs"]:
        return False
    if not isinstance(value, str) or not value.startswith(("data/", "/")):
        raise SpecError(f"--set {key}: input '{m['inp']}' of stage {m['stage']} takes a path under data/ or an "
                        f"absolute path, got {value!r}")
    problem = path_problem(value, absolute_ok=True)
    if problem:
        raise SpecError(f"--set {key}: {problem}")
    return True


def _binding_owner(spec: Spec, chain: list[str], b: str) -> str:
    for p in reversed(chain):
        if b in spec.profiles[p]["inputs"]:
            return p
    return chain[-1]


def _instance(spec, plan, t, s, variant, vparams, bindings, used, templates, variants, all_names) -> Instance:
    where = ("stages", t)
    # params
    ps = s.get("params")
    if ps is None:
        params: Any = {}
    elif isinstance(ps, str):
        found, params = get_path(plan.params, ps)
        if not found:
            raise spec.error((*where, "params"), f"profile '{plan.profile}' has no parameters '{ps}'" + suggest(ps, set(_leaf_paths(plan.params))))
        params = _copy(params)
    else:
        params = {}
        for p in ps:
            found, v = get_path(plan.params, p)
            if not found:
                raise spec.error((*where, "params"), f"profile '{plan.profile}' has no parameters '{p}'" + suggest(p, set(_leaf_paths(plan.params))))
            params[p.rpartition(".")[2]] = _copy(v)
    if vparams:
        if not isinstance(params, dict):
            raise spec.error((*where, "foreach"), "variant parameters need the stage's params to be a mapping")
        params = deep_merge(params, vparams)
    # inputs
    inputs: dict[str, InputRef] = {}
    for inp, default in s["inputs"].items():
        value = default
        for key in (f"{t}.{inp}", f"{t}[{variant}].{inp}" if variant is not None else None):
            if key is not None and key in bindings:
                value = bindings[key]
                used.add(key)
        if value is None:
            continue  # unbound: optional, absent from ctx.inputs
        keys = (*where, "inputs", inp)
        if value.startswith(("data/", "/")) or value in ("data",):
            problem = path_problem(value, absolute_ok=True)
            if problem:
                raise spec.error(keys, f"external input: {problem}")
            inputs[inp] = InputRef(path=value)
            continue
        m = REF_RE.match(value)
        if m is None:
            raise spec.error(keys, f"invalid input {value!r}: expected STAGE.OUTPUT, STAGE[VARIANT].OUTPUT or a path under data/")
        st, var, out = m["stage"], m["var"], m["out"]
        if st not in templates:
            hint = " (it is not part of profile '" + plan.profile + "'; bind this input in the profile)" if st in spec.stages else suggest(st, set(templates))
            raise spec.error(keys, f"unknown stage '{st}'{hint}")
        if out not in templates[st]["outputs"]:
            raise spec.error(keys, f"stage '{st}' has no output '{out}'" + suggest(out, set(templates[st]["outputs"])))
        vs = variants[st]
        if vs is None:
            if var is not None:
                raise spec.error(keys, f"stage '{st}' has no foreach variants; write {st}.{out}")
            inputs[inp] = InputRef(stage=st, output=out)
            continue
        if var is None:
            raise spec.error(keys, f"stage '{st}' has variants; name one, e.g. {st}[{next(iter(vs))}].{out} or {st}[*].{out}")
        if var == "{variant}":
            if variant is None or variant not in vs:
                raise spec.error(keys, f"{value!r}: stage '{st}' has no variant '{variant}'" + suggest(str(variant), set(vs)))
            inputs[inp] = InputRef(stage=f"{st}[{variant}]", output=out)
        elif any(c in var for c in "*?["):
            import fnmatch

            hits = [v for v in vs if fnmatch.fnmatchcase(v, var)]
            if not hits:
                raise spec.error(keys, f"{value!r} matches no variant of '{st}'" + suggest(var, set(vs)))
            for v in hits:
                inputs[f"{inp}[{v}]"] = InputRef(stage=f"{st}[{v}]", output=out)
        else:
            if var not in vs:
                raise spec.error(keys, f"stage '{st}' has no variant '{var}'" + suggest(var, set(vs)))
            inputs[inp] = InputRef(stage=f"{st}[{var}]", output=out)
    # entry
    entry = s.get("entry") or f"stages/{t}.py"
    entry_file, _, fn = entry.partition(":")
    problem = path_problem(entry_file, absolute_ok=False)
    if problem:
        raise spec.error((*where, "entry"), f"stage code must lie inside the project: {problem}")
    for n, d in enumerate(s.get("deps") or []):
        problem = path_problem(d, absolute_ok=True)
        if problem:
            raise spec.error((*where, "deps", str(n)), problem)
    # shards
    sh = s.get("shards")
    if isinstance(sh, str):
        found, n = get_path(plan.params, sh)
        if not found or not isinstance(n, int) or isinstance(n, bool) or n < 1 or n > MAX_SHARDS:
            raise spec.error((*where, "shards"), f"parameter '{sh}' must be an integer >= 1 (at most {MAX_SHARDS}) in profile '{plan.profile}', got {n!r}" if found else f"profile '{plan.profile}' has no parameter '{sh}'" + suggest(sh, set(_leaf_paths(plan.params))))
        sh = n
    # publish
    pub = s.get("publish")
    publish: dict[str, str] = {}
    if isinstance(pub, str):
        if len(s["outputs"]) != 1:
            raise spec.error((*where, "publish"), f"stage has {len(s['outputs'])} outputs; write publish: {{OUTPUT: PATH}}")
        publish = {s["outputs"][0]: pub}
    elif isinstance(pub, dict):
        for o in pub:
            if o not in s["outputs"]:
                raise spec.error((*where, "publish", o), f"unknown output '{o}'" + suggest(o, set(s["outputs"])))
        publish = dict(pub)
    if publish:  # the roots themselves first: with '.' every destination read as "outside the publish roots (./)"
        for n, r in enumerate(publish_roots(spec)):
            problem = publish_root_problem(r, set())
            if problem:
                raise spec.error(("publish_roots", str(n)), problem)
    for o, p in list(publish.items()):
        p2 = substitute(p, {"profile": plan.label, "variant": variant or "", "stage": t})
        if p2 is None:
            raise spec.error((*where, "publish"), f"{p!r}: only {{profile}}, {{variant}} and {{stage}} may be substituted (no format specs)")
        problem = publish_problem(p2, publish_roots(spec))
        if problem:
            raise spec.error((*where, "publish"), problem)
        publish[o] = posixpath.normpath(p2)
    return Instance(
        name=t if variant is None else f"{t}[{variant}]",
        template=t,
        variant=variant,
        entry_file=entry_file,
        function=fn or "run",
        merge_function=s.get("merge") or "merge",
        params=params,
        inputs=inputs,
        outputs=list(s["outputs"]),
        deps=list(s.get("deps") or []),
        imports=list(s.get("imports") or []),
        shards=sh,
        publish=publish,
        line=spec.line(*where),
        spec_name=spec.path.name,
        key_lines={**{f"inputs.{i}": spec.line(*where, "inputs", i) for i in s["inputs"]},
                   **{f"deps.{n}": spec.line(*where, "deps", str(n)) for n in range(len(s.get("deps") or []))},
                   "entry": spec.line(*where, "entry")},
        resources=s.get("resources"),  # made a Resources on first use (Instance.resources)
    )


def _toposort(spec: Spec, inst: dict[str, Instance]) -> dict[str, Instance]:
    state: dict[str, int] = {}
    order: list[str] = []
    stack: list[str] = []

    def visit(n: str) -> None:
        if state.get(n) == 2:
            return
        if state.get(n) == 1:
            cyc = stack[stack.index(n):] + [n]
            raise spec.error(("stages", inst[n].template), "dependency cycle: " + " -> ".join(cyc))
        state[n] = 1
        stack.append(n)
        for u in inst[n].upstream:
            visit(u)
        stack.pop()
        state[n] = 2
        order.append(n)

    for n in inst:
        visit(n)
    return {n: inst[n] for n in order}


def select(plan: Plan, patterns: list[str], until: str | None = None) -> list[str]:
    """Instances named by ``patterns`` (globs such as ``train[*]``) plus their upstream closure."""
    import fnmatch

    names = list(plan.instances)
    chosen: set[str] = set()
    if not patterns and until is None:
        return names
    for p in patterns:
        esc = p.replace("[", "[[]")
        hits = [n for n in names if n == p or plan.instances[n].template == p or fnmatch.fnmatchcase(n, esc)]
        if not hits:
            raise SpecError(f"unknown stage '{p}' in profile '{plan.profile}'" + suggest(p, set(names) | {i.template for i in plan.instances.values()}))
        chosen.update(hits)
    if until is not None:
        hits = [n for n in names if n == until or plan.instances[n].template == until]
        if not hits:
            raise SpecError(f"--until: unknown stage '{until}'" + suggest(until, set(names)))
        chosen.update(hits)
    closure: set[str] = set()
    todo = list(chosen)
    while todo:
        n = todo.pop()
        if n in closure:
            continue
        closure.add(n)
        todo.extend(plan.instances[n].upstream)
    return [n for n in names if n in closure]
