"""Stage parameter types, declared once in pipeline.yaml (``types:``) and checked at plan time.

A stage's ``types:`` maps a dotted path inside its params (``ctx.params``) to a
type expression::

    int | float | bool | str | null | any
    int >= 1      float > 0      float in [0, 1]      float in (0, 1]      int in [1, 64]
    list[int]     list[float] len 2     list[str]     one of av, cv2   (one of these YAML scalars)
    int >= 1 | null                                   (alternatives)
    device            (auto, cpu, cuda or cuda:N: a torch device, palmcast/engine/devices.py)

A path component ``*`` matches any key (``thresholds.*: float > 0``). Every
leaf of the stage's resolved params must match a declared path (so a typo in a
profile is caught) and match its type; a declared path may be absent (the stage
has a default). The values are checked with pydantic in strict mode (``yes`` is a
bool, not an int; ``"3"`` is not an int). A successful check is remembered in
``.palmcast/params/`` by the digest of the types and values, so ``status`` and a
no-op ``run`` import no pydantic.

A ``device`` value is also checked against the machine when the plan is for
``palmcast run`` (``executor`` given): a ``cuda`` or ``cuda:N`` that the local
machine, or the Ray task's reserved GPUs, cannot give stops the plan with one
line (``check_devices``). That check is never remembered: the same values may
meet another machine.
"""

from __future__ import annotations

import fnmatch
import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from palmcast.engine.errors import SpecError
from palmcast.engine.hashing import digest_bytes

if TYPE_CHECKING:
    from palmcast.engine.spec import Plan

PARAMS_CHECK_VERSION = 1
_RANGE = re.compile(r"^(int|float)\s*(?:(>=|>|<=|<)\s*(\S+)|in\s*([\[(])\s*([^,\s]+)\s*,\s*([^\])\s]+)\s*([\])]))?$")
_LIST = re.compile(r"^list\[(.+)\](?:\s+len\s+(\d+))?$")
_CHOICE = re.compile(r"^one of\s+(.+)$")


def _split_alternatives(expr: str) -> list[str]:
    """``a | list[b | c]`` -> ['a', 'list[b | c]'] (a ``|`` inside brackets or braces is not a split)."""
    out, depth, cur = [], 0, ""
    for ch in expr:
        depth += (ch in "[{(") - (ch in "]})")
        if ch == "|" and depth == 0:
            out.append(cur.strip())
            cur = ""
        else:
            cur += ch
    out.append(cur.strip())
    return out


MAX_BOUND_CHARS = 32  # a bound of 5,000 digits reached pydantic as inf ("'ge' must be coercible to an integer")
MAX_TYPE_CHARS = 1000
MAX_LIST_DEPTH = 8  # list[list[...]]: 500 levels raised RecursionError


def _number(text: str, expr: str, integer: bool = False) -> float:
    import math

    if len(text) > MAX_BOUND_CHARS:
        raise ValueError(f"bad bound {text[:20]}... in a type: {len(text)} characters, at most {MAX_BOUND_CHARS}")
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"bad bound {text!r} in {expr!r}") from None
    if not math.isfinite(v) or (integer and not v.is_integer()):
        raise ValueError(f"bad bound {text!r} in {expr!r}: expected a finite {'integer' if integer else 'number'}")
    return int(v) if integer else v


def _scalar(text: str) -> Any:
    import yaml

    return yaml.safe_load(text)


def build_type(expr: str, depth: int = 0) -> Any:
    """The pydantic type of one expression (raises ValueError naming what is wrong)."""
    if len(expr) > MAX_TYPE_CHARS:
        raise ValueError(f"a type expression of {len(expr)} characters; at most {MAX_TYPE_CHARS}")
    if depth > MAX_LIST_DEPTH:
        raise ValueError(f"lists nested more than {MAX_LIST_DEPTH} deep in a type expression")
    from typing import Annotated, Literal, Optional, Union

    from annotated_types import Ge, Gt, Le, Lt
    from pydantic import Field, StrictBool, StrictFloat, StrictInt, StrictStr, StringConstraints

    alts = _split_alternatives(expr.strip())
    types: list[Any] = []
    nullable = False
    for a in alts:
        if a == "null":
            nullable = True
        elif a == "bool":
            types.append(StrictBool)
        elif a == "str":
            types.append(StrictStr)
        elif a == "any":
            types.append(Any)
        elif a == "device":
            from palmcast.engine.devices import DEVICE_RE

            types.append(Annotated[StrictStr, StringConstraints(pattern=DEVICE_RE)])
        elif m := _RANGE.match(a):
            base = StrictInt if m[1] == "int" else Union[StrictInt, StrictFloat]  # noqa: UP007 - a runtime type
            bounds: list[Any] = []
            if m[2]:
                bounds.append({">=": Ge, ">": Gt, "<=": Le, "<": Lt}[m[2]](_number(m[3], expr, m[1] == "int")))
            elif m[4]:
                bounds.append((Ge if m[4] == "[" else Gt)(_number(m[5], expr, m[1] == "int")))
                bounds.append((Le if m[7] == "]" else Lt)(_number(m[6], expr, m[1] == "int")))
            types.append(Annotated[base, *bounds] if bounds else base)
        elif m := _LIST.match(a):
            n = int(m[2]) if m[2] else None
            inner = build_type(m[1], depth + 1)
            types.append(Annotated[list[inner], Field(min_length=n, max_length=n)] if n is not None else list[inner])
        elif m := _CHOICE.match(a):
            choices = tuple(_scalar(c.strip()) for c in m[1].split(","))
            types.append(Literal[choices])
        else:
            raise ValueError(f"unknown type {a!r} in {expr!r} (valid: int, float, bool, str, null, any, "
                             "int >= 1, float in [0, 1], list[int] len 2, one of a, b, device; alternatives with |)")
    if not types:
        return type(None)
    t = types[0] if len(types) == 1 else Union[tuple(types)]  # noqa: UP007
    return Optional[t] if nullable else t  # noqa: UP045


def _leaves(d: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted path, value) of every non-mapping value (an empty mapping is a leaf)."""
    if isinstance(d, dict) and d:
        out: list[tuple[str, Any]] = []
        for k, v in d.items():
            out.extend(_leaves(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return [(prefix, d)] if prefix else []


def _declared(types: dict[str, str], path: str) -> str | None:
    """The declared pattern that covers ``path`` (exact, ``*`` per component, or an ``any`` ancestor)."""
    parts = path.split(".")
    for pat in types:
        pp = pat.split(".")
        if len(pp) == len(parts) and all(fnmatch.fnmatchcase(a, b) for a, b in zip(parts, pp, strict=True)):
            return pat
    for pat, expr in types.items():
        pp = pat.split(".")
        if expr.strip() == "any" and len(pp) < len(parts) and all(fnmatch.fnmatchcase(a, b) for a, b in zip(parts, pp, strict=False)):
            return pat
    return None


def _origin(plan: Plan, template: str, variant: str | None, path: str) -> str:
    """Where a stage parameter's value was set: ``--set KEY`` or ``pipeline.yaml:LINE: key.path``."""
    from palmcast.engine.resolve import get_path, profile_chain

    spec = plan.spec
    s = spec.stages[template]
    fe = s.get("foreach")
    if isinstance(fe, str):
        fe = spec.stages.get(fe, {}).get("foreach")
    if variant is not None and isinstance(fe, dict) and get_path(fe.get(variant) or {}, path)[0]:
        keys = ("stages", template, "foreach", variant, *path.split("."))
        return f"{spec.path.name}:{spec.line(*keys)}: {'.'.join(keys)}"
    ps = s.get("params")
    if isinstance(ps, list):  # [train, model]: ctx.params = {train: ..., model: ...}
        head, _, rest = path.partition(".")
        full = next((p for p in ps if p.rpartition(".")[2] == head), head) + ("." + rest if rest else "")
    else:
        full = f"{ps}.{path}" if ps else path
    if full in plan.overrides:
        return f"--set {full}"
    for prof in reversed(profile_chain(spec, plan.profile)):
        if get_path(spec.profiles[prof]["params"], full)[0]:
            keys = ("profiles", prof, "params", *full.split("."))
            return f"{spec.path.name}:{spec.line(*keys)}: {'.'.join(keys)}"
    return f"{spec.path.name}:{spec.line('stages', template)}: stages.{template} params {path}"


def _show(v: Any) -> str:
    return json.dumps(v) if not isinstance(v, str) else repr(v)


def _expected(expr: str) -> str:
    """The type as a message shows it (a ``device`` spelled out)."""
    if "device" in _split_alternatives(expr):
        from palmcast.engine.devices import DEVICE_CHOICES

        return f"{expr} ({DEVICE_CHOICES})"
    return expr


def check_plan(plan: Plan, cache_dir: Path | None, executor: str | None = None) -> None:
    """Raise a one-line ``SpecError`` for the first parameter that breaks its stage's ``types:``.

    ``executor`` (``local`` or ``ray``: the plan is to be built) also checks every ``device``
    parameter against what the machine, or a Ray task, can give (``check_devices``).
    """
    typed = {n: i for n, i in plan.instances.items() if plan.spec.stages[i.template].get("types")}
    if not typed:
        return
    _check_types(plan, typed, cache_dir)
    if executor is not None:
        check_devices(plan, typed, executor)


def check_devices(plan: Plan, typed: dict[str, Any], executor: str) -> None:
    """Raise one line for the first ``device`` parameter asking for a GPU the builder lacks.

    Only a value other than auto/cpu looks at the machine (torch in a subprocess, once).
    """
    from palmcast.engine.resolve import get_path

    paths: dict[str, list[str]] = {}
    for inst in typed.values():
        if inst.template not in paths:
            types = plan.spec.stages[inst.template]["types"]
            paths[inst.template] = [p for p, e in types.items() if "device" in _split_alternatives(e) and "*" not in p]
        for path in paths[inst.template]:
            found, value = get_path(inst.params, path)
            if not found or not isinstance(value, str) or value.strip().lower() in ("auto", "cpu"):
                continue
            from palmcast.engine import devices

            problem = (devices.ray_problem(value, inst.resources.gpus, inst.template) if executor == "ray"
                       else devices.local_problem(value))
            if problem:
                raise SpecError(f"{_origin(plan, inst.template, inst.variant, path)}: {problem}")


def _check_types(plan: Plan, typed: dict[str, Any], cache_dir: Path | None) -> None:
    blob = json.dumps([PARAMS_CHECK_VERSION, {n: [plan.spec.stages[i.template]["types"], i.params] for n, i in typed.items()}],
                      sort_keys=True, default=str).encode()
    marker = cache_dir / "params" / digest_bytes(blob) if cache_dir is not None else None
    if marker is not None and marker.exists():
        return
    from pydantic import TypeAdapter, ValidationError

    adapters: dict[tuple[str, str], Any] = {}
    for t in sorted({i.template for i in typed.values()}):  # every expression, also of absent params
        for pat, expr in plan.spec.stages[t]["types"].items():
            try:
                adapters[(t, pat)] = TypeAdapter(build_type(expr), config={"strict": True})
            except (ValueError, TypeError) as e:
                raise plan.spec.error(("stages", t, "types", pat), str(e)) from None
    for inst in typed.values():
        types: dict[str, str] = plan.spec.stages[inst.template]["types"]
        for path, value in _leaves(inst.params):
            pat = _declared(types, path)
            if pat is None:
                from palmcast.engine.spec import suggest

                where = _origin(plan, inst.template, inst.variant, path)
                raise SpecError(f"{where}: stage '{inst.template}' declares no parameter '{path}' under types:"
                                + suggest(path, set(types)))
            expr = types[pat]
            if expr.strip() == "any":
                continue
            try:
                adapters[(inst.template, pat)].validate_python(value)
            except ValidationError:
                where = _origin(plan, inst.template, inst.variant, path)
                raise SpecError(f"{where}: expected {_expected(expr)}, got {_show(value)} ({type(value).__name__})") from None
    if marker is not None:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
