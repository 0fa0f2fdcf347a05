"""Load and validate pipeline.yaml; the types a resolved pipeline is made of.

Loading parses YAML (keeping line numbers and rejecting duplicate keys) and
validates the shape with pydantic (``schema.py``). The validated result is
cached under ``.palmcast/spec/<blake3 of the file>.json``, so ``status`` and a
no-op ``run`` import neither yaml nor pydantic. ``resolve.py`` turns it into a
``Plan`` for one profile. Every problem is a ``SpecError`` of one line:
``pipeline.yaml:LINE: key.path: what is wrong (what is valid)``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from palmcast.engine.errors import SpecError
from palmcast.engine.hashing import digest_bytes
from palmcast.engine.jsonio import is_str_map, read_cache, write_cache

if TYPE_CHECKING:
    from palmcast.engine.resources import Resources

SPEC_CACHE_VERSION = 1
# Bounds on what one spec may ask for: names become file names (a path component is at
# most 255 bytes), and shard and variant counts are work the planner does before any check.
MAX_NAME = 64
MAX_SHARDS = 10_000
MAX_VARIANTS = 10_000
MAX_INSTANCES = 100_000
REF_RE = re.compile(r"^(?P<stage>[a-z][a-z0-9_-]*)(\[(?P<var>[^\]]+)\])?\.(?P<out>[A-Za-z_][A-Za-z0-9_-]*)$")
BIND_RE = re.compile(r"^(?P<stage>[a-z][a-z0-9_-]*)(\[(?P<var>[^\]]+)\])?\.(?P<inp>[A-Za-z_][A-Za-z0-9_-]*)$")


def edit_distance(a: str, b: str) -> int:
    """Optimal-string-alignment distance: insertions, deletions, substitutions and swaps of
    neighbours each cost 1 (so the typo ``trian`` is 1 from ``train``)."""
    prev2: list[int] = []
    prev = list(range(len(b) + 1))
    for i in range(1, len(a) + 1):
        cur = [i] + [0] * len(b)
        for j in range(1, len(b) + 1):
            cost = 0 if a[i - 1] == b[j - 1] else 1
            cur[j] = min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + cost)
            if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                cur[j] = min(cur[j], prev2[j - 2] + 1)
        prev2, prev = prev, cur
    return prev[len(b)]


def suggest(word: str, options: list[str] | set[str]) -> str:
    """' (did you mean 'x'?)' (nearest by edit distance first) or the list of valid options."""
    import difflib

    opts = sorted(options)
    close = set(difflib.get_close_matches(word, opts, n=len(opts) or 1, cutoff=0.5))
    close |= {o for o in opts if edit_distance(word, o) <= max(1, len(word) // 3)}
    near = sorted(close, key=lambda o: (edit_distance(word, o), -difflib.SequenceMatcher(None, word, o).ratio(), o))[:3]
    if near:
        return " (did you mean " + " or ".join(f"'{n}'" for n in near) + "?)"
    return f" (valid: {', '.join(opts) if opts else 'none'})"


class InputRef:
    """A stage input: another instance's output, or an external path/glob (immutable)."""

    __slots__ = ("stage", "output", "path")
    stage: str | None  # producing instance, e.g. "train[goal]"
    output: str | None
    path: str | None  # external path or glob (relative to the root, or absolute)

    def __init__(self, stage: str | None = None, output: str | None = None, path: str | None = None) -> None:
        object.__setattr__(self, "stage", stage)
        object.__setattr__(self, "output", output)
        object.__setattr__(self, "path", path)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"InputRef is immutable (cannot set {name!r})")

    def __eq__(self, other: object) -> bool:
        return type(other) is InputRef and (self.stage, self.output, self.path) == (other.stage, other.output, other.path)

    def __hash__(self) -> int:
        return hash((self.stage, self.output, self.path))

    def __repr__(self) -> str:
        return f"InputRef(stage={self.stage!r}, output={self.output!r}, path={self.path!r})"

    def __reduce__(self) -> tuple[Any, ...]:
        return (InputRef, (self.stage, self.output, self.path))


# Plain classes, not dataclasses: `dataclasses` imports `inspect` (with ast, dis, tokenize),
# about 30 ms of every command's start-up on the status path (docs/engine.md, "Speed").
class Instance:
    """One runnable stage instance (a foreach variant, or a plain stage)."""

    def __init__(self, name: str, template: str, variant: str | None, entry_file: str, function: str,
                 merge_function: str, params: Any, inputs: dict[str, InputRef], outputs: list[str], deps: list[str],
                 imports: list[str], shards: int | None, publish: dict[str, str], line: int,
                 spec_name: str = "pipeline.yaml", key_lines: dict[str, int] | None = None,
                 resources: Resources | dict[str, Any] | None = None) -> None:
        self.name = name
        self.template = template
        self.variant = variant
        self.entry_file = entry_file
        self.function = function
        self.merge_function = merge_function
        self.params = params
        self.inputs = inputs
        self.outputs = outputs
        self.deps = deps
        self.imports = imports
        self.shards = shards
        self.publish = publish
        self.line = line
        self.spec_name = spec_name
        self.key_lines = key_lines if key_lines is not None else {}  # "inputs.x", "deps.0" -> line in the spec
        self._resources = resources  # the validated `resources:` mapping until first asked for
        self.bound: dict[str, str] = {}  # input -> where the profile (or --set) bound it: "pipeline.yaml:9: profiles.p.inputs.s.x"

    @property
    def resources(self) -> Resources:
        """What each unit reserves (Ray executor); built on first use, so planning need not import it."""
        r = self._resources
        if r is None or isinstance(r, dict):
            from palmcast.engine.resources import Resources

            r = self._resources = Resources.from_spec(r)
        return r

    def at(self, *keys: str) -> str:
        """``pipeline.yaml:LINE: stages.T.KEY`` for messages about one of this stage's keys."""
        k = ".".join(keys)
        return f"{self.spec_name}:{self.key_lines.get(k, self.line)}: stages.{self.template}.{k}"

    @property
    def upstream(self) -> list[str]:
        return sorted({r.stage for r in self.inputs.values() if r.stage is not None})

    def __repr__(self) -> str:
        return f"Instance({self.name!r})"


class Spec:
    """The validated file (shape only), with a line for each key path."""

    def __init__(self, path: Path, data: dict[str, Any], lines: dict[tuple[str, ...], int], digest: str) -> None:
        self.path = path
        self.data = data
        self.lines = lines
        self.digest = digest

    def line(self, *keys: str) -> int:
        """The line of the longest prefix of ``keys`` present in the file."""
        for n in range(len(keys), -1, -1):
            ln = self.lines.get(tuple(keys[:n]))
            if ln is not None:
                return ln
        return 1

    def error(self, keys: tuple[str, ...], msg: str) -> SpecError:
        where = ".".join(keys)
        return SpecError(f"{self.path.name}:{self.line(*keys)}: {where + ': ' if where else ''}{msg}")

    @property
    def profiles(self) -> dict[str, Any]:
        return self.data["profiles"]

    @property
    def stages(self) -> dict[str, Any]:
        return self.data["stages"]


class Plan:
    """A resolved pipeline: instances in topological order for one profile."""

    def __init__(self, spec: Spec, profile: str, params: dict[str, Any], overrides: dict[str, Any],
                 instances: dict[str, Instance] | None = None, name: str | None = None) -> None:
        self.spec = spec
        self.profile = profile
        self.params = params
        self.overrides = overrides
        self.instances = instances if instances is not None else {}
        self.name = name  # a named run (``--name``, or derived from ``--set``): publishes under it

    @property
    def label(self) -> str:
        """Where this plan publishes (``artifacts/latest/<label>``, ``{profile}`` in publish paths)."""
        return self.name or self.profile

    def downstream(self) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {n: [] for n in self.instances}
        for inst in self.instances.values():
            for u in inst.upstream:
                out[u].append(inst.name)
        return out


# ---------------------------------------------------------------- loading


def _valid_validated(d: Any) -> bool:
    """Whether cached validation output has the shape resolve.py reads (a damaged cache is rebuilt)."""
    return (isinstance(d, dict)
            and is_str_map(d.get("profiles"), lambda p: isinstance(p, dict) and isinstance(p.get("params"), dict)
                           and is_str_map(p.get("inputs"), lambda v: v is None or isinstance(v, str)))
            and is_str_map(d.get("stages"), lambda s: isinstance(s, dict) and isinstance(s.get("outputs"), list)
                           and is_str_map(s.get("inputs"), lambda v: v is None or isinstance(v, str))
                           and isinstance(s.get("deps"), list) and isinstance(s.get("imports"), list)))


def _valid_spec_cache(c: Any) -> bool:
    return (isinstance(c, dict) and (c.get("v") != SPEC_CACHE_VERSION or (
        _valid_validated(c["data"]) and isinstance(c["lines"], list)
        and all(isinstance(k, list) and all(isinstance(x, str) for x in k) and isinstance(v, int) for k, v in c["lines"]))))


def _valid_shape_cache(c: Any) -> bool:
    return isinstance(c, dict) and (c.get("v") != SPEC_CACHE_VERSION or _valid_validated(c["data"]))


def _yaml_line(e: Any) -> int:
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    return mark.line + 1 if mark is not None else 1


MAX_INT_DIGITS = 100  # 5,000 digits hit Python's integer-conversion limit: a ValueError traceback
_LONG_INT = re.compile(r"[-+]?[0-9_]+")


def _yaml_tree(text: str, fname: str) -> tuple[Any, dict[tuple[str, ...], int]]:
    import yaml

    loader = yaml.CSafeLoader if hasattr(yaml, "CSafeLoader") else yaml.SafeLoader
    if "*" in text:  # refuse aliases before anything expands them (a nested alias bomb)
        try:
            for ev in yaml.parse(text, Loader=loader):
                if isinstance(ev, yaml.AliasEvent):
                    raise SpecError(f"{fname}:{ev.start_mark.line + 1}: YAML aliases (*{ev.anchor}) are not supported; "
                                    "write the value out (or share parameters with a profile's extends)")
        except yaml.YAMLError:
            pass  # reported with its line by compose below
    try:
        node = yaml.compose(text, Loader=yaml.CSafeLoader if hasattr(yaml, "CSafeLoader") else yaml.SafeLoader)
    except RecursionError:
        raise SpecError(f"{fname}:1: the file nests values too deeply to be read") from None
    except yaml.YAMLError as e:
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise SpecError(f"{fname}:{_yaml_line(e)}: YAML syntax error: {problem}") from None
    if node is None:
        raise SpecError(f"{fname}:1: the file is empty (expected a mapping with 'profiles' and 'stages')")
    lines: dict[tuple[str, ...], int] = {(): 1}

    def walk(n: Any, path: tuple[str, ...]) -> None:
        if isinstance(n, yaml.MappingNode):
            seen: set[str] = set()
            for k, v in n.value:
                key = str(k.value)
                if key in seen:
                    raise SpecError(f"{fname}:{k.start_mark.line + 1}: {'.'.join((*path, key))}: duplicate key")
                seen.add(key)
                lines[(*path, key)] = k.start_mark.line + 1
                walk(v, (*path, key))
        elif isinstance(n, yaml.SequenceNode):
            for i, v in enumerate(n.value):
                lines[(*path, str(i))] = v.start_mark.line + 1
                walk(v, (*path, str(i)))
        elif not n.style and len(n.value) > MAX_INT_DIGITS and _LONG_INT.fullmatch(n.value):  # plain, not quoted
            raise SpecError(f"{fname}:{n.start_mark.line + 1}: {'.'.join(path)}: an integer of {len(n.value)} digits; "
                            f"at most {MAX_INT_DIGITS}")

    try:
        walk(node, ())
    except RecursionError:
        raise SpecError(f"{fname}:1: the file nests values too deeply to be read") from None
    try:
        data = yaml.load(text, Loader=yaml.CSafeLoader if hasattr(yaml, "CSafeLoader") else yaml.SafeLoader)
    except yaml.YAMLError as e:  # e.g. a !!python/object tag, which the safe loader refuses
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise SpecError(f"{fname}:{_yaml_line(e)}: YAML error: {problem}") from None
    return data, lines


_UNION_TAG = re.compile(r"^(constrained-str|str|int|float|bool|none|any|[a-z_-]+\[.*\])$")


def _file_loc(loc: tuple[str, ...], lines: dict[tuple[str, ...], int]) -> tuple[str, ...]:
    """A pydantic error location as a key path of the file: union-member tags such as
    ``dict[constrained-str,dict[str,any]]`` and the ``[key]`` marker are dropped."""
    out: list[str] = []
    for x in loc:
        if (*out, x) not in lines and (x == "[key]" or _UNION_TAG.match(x)):
            continue
        out.append(x)
    return tuple(out)


def _validate(data: Any, lines: dict[tuple[str, ...], int], path: Path) -> dict[str, Any]:
    from pydantic import ValidationError

    from palmcast.engine import schema

    spec = Spec(path, {}, lines, "")
    if not isinstance(data, dict):
        raise spec.error((), f"expected a mapping with 'profiles' and 'stages', got {type(data).__name__}")
    try:
        model = schema.PipelineSpec.model_validate(data)
    except ValidationError as e:
        msgs: dict[tuple[str, ...], list[str]] = {}
        branch_locs: set[tuple[str, ...]] = set()  # where a union branch failed only on the value's type
        for err in e.errors():
            loc = _file_loc(tuple(str(x) for x in err["loc"]), lines)
            if err["type"].endswith("_type") and len(loc) < len(err["loc"]):
                branch_locs.add(loc)
            # drop union-member tags such as 'int' / 'constrained-str' that are not in the file
            while loc and loc not in lines and len(loc) > 1 and loc[:-1] in lines and err["type"] != "extra_forbidden" and err["type"] != "missing":
                loc = loc[:-1]
            if err["type"] == "extra_forbidden":
                parent = loc[:-1]
                model_cls = (
                    schema.PipelineSpec if not parent else schema.ResourcesSpec if parent[-1] == "resources"
                    else schema.StageSpec if parent[0] == "stages" else schema.ProfileSpec
                )
                msg = f"unknown key '{loc[-1]}'" + suggest(loc[-1], set(model_cls.model_fields))
            elif err["type"] == "missing":
                msg = f"missing required key '{loc[-1]}'"
                spec_loc = loc[:-1]
                msgs.setdefault(spec_loc, []).append(msg)
                continue
            else:
                msg = err["msg"].replace("Input should be", "expected").replace("Input should", "expected")
                msg = msg.replace("String should", "expected a string to")
                if err["type"] == "string_pattern_mismatch":
                    msg = f"invalid name {err['input']!r}: {msg}"
            msgs.setdefault(loc, []).append(msg)
        # "ouputs: [...]" is one problem, not two: drop "missing 'outputs'" when an unknown key suggests it
        for loc in list(msgs):
            for m in list(msgs[loc]):
                if m.startswith("unknown key") and "did you mean" in m:
                    near = m.split("did you mean ", 1)[1].split("'")[1]
                    miss = msgs.get(loc[:-1], [])
                    if f"missing required key '{near}'" in miss:
                        miss.remove(f"missing required key '{near}'")
                        if not miss:
                            del msgs[loc[:-1]]
        # `foreach: {"a/b": {}}`: the bad key is the problem, not "expected a list" from another branch
        for loc in branch_locs:
            if loc in msgs and any(k != loc and k[: len(loc)] == loc for k in msgs):
                del msgs[loc]
        first_loc = sorted(msgs, key=lambda k: spec.line(*k))
        out = []
        for loc in first_loc:
            uniq = list(dict.fromkeys(msgs[loc]))
            out.append(str(spec.error(loc, " or ".join(uniq))))
        raise SpecError("\n".join(out)) from None
    return model.model_dump(mode="json")


def load_spec(path: Path, cache_dir: Path | None) -> Spec:
    """Read and validate ``path``; reuse the cached validation when the bytes are unchanged."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise SpecError(f"{path}: cannot read the pipeline file ({e.strerror}); run in the project root or pass -C DIR") from None
    digest = digest_bytes(raw)
    cache_file = cache_dir / f"{digest}.json" if cache_dir is not None else None
    c = read_cache(cache_file, _valid_spec_cache)
    if c is not None and c.get("v") == SPEC_CACHE_VERSION:
        return Spec(path, c["data"], {tuple(k): v for k, v in c["lines"]}, digest)
    try:
        text = raw.decode()
    except UnicodeDecodeError as e:
        raise SpecError(f"{path.name}:1: not UTF-8 text ({e.reason})") from None
    data, lines = _yaml_tree(text, path.name)
    shape = _shape_digest(data)
    shape_file = cache_dir / f"shape-{shape}.json" if cache_dir is not None and shape is not None else None
    validated = None
    c = read_cache(shape_file, _valid_shape_cache)
    if c is not None and c.get("v") == SPEC_CACHE_VERSION:
        try:
            validated = c["data"]
            for name, prof in validated["profiles"].items():
                prof["params"] = data["profiles"][name].get("params", {})
            if set(validated["profiles"]) != set(data["profiles"]):
                validated = None
        except (KeyError, AttributeError, TypeError):
            validated = None
    if validated is None:
        validated = _validate(data, lines, path)
        if shape_file is not None:
            _write_json(shape_file, {"v": SPEC_CACHE_VERSION, "data": validated})
    if cache_file is not None:
        _write_json(cache_file, {"v": SPEC_CACHE_VERSION, "data": validated, "lines": [[list(k), v] for k, v in lines.items()]})
    return Spec(path, validated, lines, digest)


def _write_json(p: Path, obj: Any) -> None:
    write_cache(p, obj)  # a cache: disk full here must not stop the command


def _shape_digest(data: Any) -> str | None:
    """Digest of the file with every profile's ``params`` masked, or None if not applicable.

    Profile params are free-form (any mapping with string keys), so a file that
    differs from an already validated one only in param values needs no new
    schema validation: editing a parameter does not pay for importing pydantic.
    """
    try:
        profiles = data["profiles"]
        masked = dict(data, profiles={})
        for name, prof in profiles.items():
            params = prof.get("params", {})
            if not isinstance(params, dict) or not all(isinstance(k, str) for k in params):
                return None
            json.dumps(params)  # plain JSON values only (no YAML timestamps etc.)
            masked["profiles"][name] = dict(prof, params=None)
        return digest_bytes(json.dumps(masked, sort_keys=True).encode())
    except (TypeError, AttributeError, KeyError, ValueError):
        return None
