"""Cache keys: what a stage instance's result depends on, and its digest.

``key = BLAKE3(canonical_json(components))[:32]`` where ``components`` holds:
the key-schema version, the Python version, the entry point, the variant, the
resolved params, each input (upstream artifact key + output name, or the
content digest of an external path), the output names, the digest of every
project source file the stage imports transitively (``codehash``), the
versions of the third-party distributions those files import, the digests of
the declared ``deps`` files, and the shard count. Timings, hosts and commits
are never part of it. A shard's key is ``BLAKE3(json([stage key, i, n]))[:32]``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from palmcast.engine.codehash import CodeAnalyser, CodeClosure, PackageIndex
from palmcast.engine.errors import CodeAnalysisError, SpecError
from palmcast.engine.hashing import StatCache, digest_json
from palmcast.engine.spec import Instance, Plan

KEY_SCHEMA = 1
KEY_LEN = 32


def shard_key(stage_key: str, index: int, count: int) -> str:
    """The key of shard ``index`` of ``count`` of the stage with ``stage_key``."""
    return digest_json(["shard", stage_key, index, count])[:KEY_LEN]


def _is_magic(p: str) -> bool:
    return any(c in p for c in "*?[")


class Keyed:
    """An instance with its key, key components and resolved input paths."""

    def __init__(self, instance: Instance, key: str, components: dict[str, Any], input_paths: dict[str, Path]) -> None:
        self.instance = instance
        self.key = key
        self.components = components
        self.input_paths = input_paths  # external inputs only (stage inputs come from the store)


class KeyMaker:
    """Computes keys for the instances of a plan (caches shared with the project)."""

    def __init__(self, root: Path, cache_dir: Path) -> None:
        self.root = root
        self.stat = StatCache(cache_dir / "statcache.json")
        self.code = CodeAnalyser(root, cache_dir / "codecache.json")
        self.packages = PackageIndex(cache_dir / "packages.json", {os.path.abspath(root), os.path.abspath(".")})
        self._closures: dict[tuple[str, tuple[str, ...]], CodeClosure] = {}

    def save(self) -> None:
        self.stat.save()
        self.code.save()

    def external(self, inst: Instance, name: str, pattern: str) -> tuple[Path, str]:
        """(path given to the stage, content digest) of an external input."""
        base = Path(pattern) if os.path.isabs(pattern) else self.root / pattern
        if _is_magic(pattern):
            hits = bounded_glob(self.root, os.fspath(base), pattern, f"{inst.at('inputs', name)}: stage {inst.name}: input '{name}'")
            if not hits:
                raise SpecError(f"{inst.at('inputs', name)}: stage {inst.name}: input '{name}': the glob {pattern!r} matches no file")
            entries = []
            for h in hits:
                rel = os.path.relpath(h, self.root)
                entries.append([rel, self.stat.path_digest(Path(h))])
            prefix = Path(pattern.split("*")[0].split("?")[0].split("[")[0])
            shown = prefix if prefix.is_absolute() else self.root / prefix
            return (shown if shown.is_dir() else shown.parent), digest_json(entries)
        if not base.exists():
            where = inst.bound.get(name)
            if where is not None:  # bound by the profile (or --set): name the binding, the line to change
                raise MissingInput(f"{where}: {pattern} does not exist (input '{name}' of stage {inst.name}; create it, "
                                   "or bind the input to another path)", inst.name, name, pattern, where)
            raise MissingInput(f"{inst.at('inputs', name)}: stage {inst.name}: input '{name}': {pattern} does not exist "
                               "(create it, or bind the input to another path in the profile)", inst.name, name, pattern,
                               inst.at('inputs', name))
        special = special_file(base)
        if special:
            raise SpecError(f"{inst.at('inputs', name)}: stage {inst.name}: input '{name}': {pattern} is {special}; "
                            "an input is a regular file or a directory")
        return base, self.stat.path_digest(base)

    def closure(self, inst: Instance) -> CodeClosure:
        ck = (inst.entry_file, tuple(inst.imports))
        c = self._closures.get(ck)
        if c is None:
            from palmcast.engine.paths import inside

            if not inside(os.fspath(self.root), os.fspath(self.root / inst.entry_file)):
                raise CodeAnalysisError(f"{inst.at('entry')}: {inst.entry_file} resolves outside the project "
                                        "(a symlink?); stage code must lie inside the project")
            c = self.code.closure(inst.entry_file, inst.imports)
            if c.dynamic and not inst.imports:
                raise CodeAnalysisError(
                    f"{c.dynamic[0]} imports by name at run time, which import analysis cannot follow; "
                    f"list the modules it loads under 'imports:' of stage '{inst.template}' in pipeline.yaml"
                )
            self._closures[ck] = c
        return c

    def deps(self, inst: Instance) -> dict[str, str]:
        out: dict[str, str] = {}
        root = os.fspath(self.root)
        for n, d in enumerate(inst.deps):
            full = os.fspath(self.root / d)  # an absolute d stays itself
            where = f"{inst.at('deps', str(n))}: stage {inst.name}: deps {d!r}"
            if _is_magic(d):
                hits = bounded_glob(self.root, full, d, where)
            else:
                hits = [full] if os.path.exists(full) else []
            if not hits:
                raise SpecError(f"{where}: {d} does not exist" if os.path.isabs(d) else f"{where} matches no file under {self.root}")
            for h in hits:
                p = Path(h)
                special = special_file(p)
                if special:
                    raise SpecError(f"{where}: {h} is {special}; deps are regular files or directories")
                files = [p] if p.is_file() else [p / rel for rel, _ in _walk(p)]
                for f in files:
                    rel = os.path.relpath(f, root)
                    name = Path(rel).as_posix() if rel != ".." and not rel.startswith("../") else os.fspath(f)  # absolute deps keep their path
                    out[name] = self.stat.digest(os.fspath(f))
        return out

    def key(self, inst: Instance, upstream: dict[str, str]) -> Keyed:
        """Key of ``inst`` given the keys of the instances it reads from."""
        inputs: dict[str, Any] = {}
        paths: dict[str, Path] = {}
        for name, ref in inst.inputs.items():
            if ref.stage is not None:
                inputs[name] = {"stage": upstream[ref.stage], "output": ref.output, "from": ref.stage}
            else:
                p, d = self.external(inst, name, ref.path or "")
                paths[name] = p
                inputs[name] = {"path": ref.path, "digest": d}
        c = self.closure(inst)
        comp: dict[str, Any] = {
            "schema": KEY_SCHEMA,
            "python": f"{sys.implementation.name}-{sys.version_info[0]}.{sys.version_info[1]}",
            "entry": f"{inst.entry_file}:{inst.function}" + (f"+{inst.merge_function}" if inst.shards else ""),
            "variant": inst.variant,
            "params": inst.params,
            "inputs": inputs,
            "outputs": inst.outputs,
            "code": c.files,
            "packages": self.packages.versions(c.third_party),
            "deps": self.deps(inst),
            "shards": inst.shards,
        }
        return Keyed(inst, digest_json(comp)[:KEY_LEN], comp, paths)

    def keys(self, plan: Plan, names: list[str] | None = None) -> dict[str, Keyed]:
        """Keys of ``names`` (default: all instances) and of everything upstream of them."""
        return self.keys_or_waiting(plan, names, tolerate=False)[0]

    def keys_or_waiting(self, plan: Plan, names: list[str] | None = None,
                        tolerate: bool = True) -> tuple[dict[str, Keyed], dict[str, str]]:
        """Keys as ``keys`` gives them, and the instances that cannot be keyed yet because an external
        input that the profile (or ``--set``) binds does not exist (``tolerate``): ``{instance: why}``, its
        dependants waiting on it (``status`` of the paper profile before FrankMocap has run)."""
        want: set[str] = set(plan.instances) if names is None else set()
        todo = list(names or [])
        while todo:
            n = todo.pop()
            if n not in want:
                want.add(n)
                todo.extend(plan.instances[n].upstream)
        out: dict[str, Keyed] = {}
        waiting: dict[str, str] = {}
        for n, inst in plan.instances.items():  # topological order
            if n not in want:
                continue
            blocked = [u for u in inst.upstream if u in waiting]
            if blocked:
                waiting[n] = f"waiting for {blocked[0]}"
                continue
            try:
                out[n] = self.key(inst, {u: out[u].key for u in inst.upstream})
            except MissingInput as e:
                if not tolerate or e.input_name not in inst.bound:  # a stage's own path stays an error
                    raise
                waiting[n] = f"waiting for input '{e.input_name}': {e.path} does not exist yet (bound at {e.where})"
        return out, waiting


class MissingInput(SpecError):
    """An external input that does not exist (yet): ``status`` shows its stage as waiting for it."""

    def __init__(self, msg: str, stage: str, input_name: str, path: str, where: str) -> None:
        super().__init__(msg)
        self.stage, self.input_name, self.path, self.where = stage, input_name, path, where


MAX_GLOB_MATCHES = 200_000  # a glob of inputs or deps: more matches than this is an error, not a walk of the disk


def bounded_glob(root: Path, full: str, pattern: str, where: str) -> list[str]:
    """The sorted matches of glob ``full`` (``pattern`` as written), walking only below the
    directory above its first wildcard; one ``SpecError`` line when that directory is the
    filesystem's root or one above the project (``/**`` walked the whole filesystem: a glob
    reaches outside the project only below a directory it names), or past ``MAX_GLOB_MATCHES``."""
    import glob
    from itertools import islice

    from palmcast.engine.errors import SpecError

    base = os.path.dirname(full.split("*")[0].split("?")[0].split("[")[0]) or "/"
    real, top = os.path.realpath(base), os.path.realpath(root)
    if "**" in pattern and (real == "/" or top.startswith(real.rstrip("/") + "/")):
        raise SpecError(f"{where}: the glob would walk {real} and everything below it (the whole file system, "
                        "or the directories above the project); start it at a directory of its own")
    hits = list(islice(glob.iglob(full, recursive=True), MAX_GLOB_MATCHES + 1))
    if len(hits) > MAX_GLOB_MATCHES:
        raise SpecError(f"{where}: the glob matches more than {MAX_GLOB_MATCHES} paths; name a narrower one")
    return sorted(hits)


def special_file(p: Path) -> str | None:
    """What ``p`` is in words when it is neither a regular file nor a directory (symlinks
    followed: a dataset may be linked in), else None. Hashing a device or FIFO never ends
    (``/dev/zero``) or reads something else each time (``/dev/urandom``)."""
    import stat

    try:
        mode = os.stat(p).st_mode
    except OSError:
        return None
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    from palmcast.engine.outputs import kind

    return kind(mode)


def _walk(p: Path) -> list[tuple[str, os.stat_result]]:
    from palmcast.engine.hashing import walk_files

    return walk_files(p)
