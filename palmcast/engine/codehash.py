"""Static import analysis: which source files and distributions a stage depends on.

Nothing here imports the analysed code. From the stage module, every
``import``/``from ... import`` (at any depth of the file, including inside
functions and ``try`` blocks) is followed:

- a module found under the project root (``root/a/b.py``, ``root/a/b/__init__.py``,
  plus every parent ``__init__.py``) is a *project module*: its digest enters
  the key and its own imports are followed;
- a standard-library module is ignored (the Python version is in the key);
- anything else is *third-party*: its top-level name is mapped to the
  installed distribution(s) and their versions through
  ``importlib.metadata.packages_distributions`` (cached, see ``PackageIndex``).

A file's digest is BLAKE3 over ``ast.dump`` of its syntax tree with docstrings
removed: comment-only, formatting-only and docstring-only edits do not
invalidate; any other change does. Calls that import by a computed name at run
time (``importlib.import_module(name)``, ``__import__(name)``,
``spec_from_file_location``, ...) cannot be followed: they are an error unless
the stage declares the modules in ``imports:``; with a string literal
(``__import__("_codecs")``) they count as a plain import.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from palmcast.engine.closurecache import ClosureCache
from palmcast.engine.errors import CodeAnalysisError
from palmcast.engine.hashing import RACY_NS, digest_bytes, settled
from palmcast.engine.jsonio import is_str_map, read_cache, warn, write_cache

CODE_CACHE_VERSION = 2  # 2: ctime_ns added to the stat signature


def _valid_code_entry(e: Any) -> bool:
    # [size, mtime_ns, inode, ctime_ns, module, digest, imports, dynamic]
    return (isinstance(e, list) and len(e) == 8 and all(isinstance(x, int) for x in e[:4])
            and isinstance(e[4], str) and isinstance(e[5], str)
            and all(isinstance(x, list) and all(isinstance(y, str) for y in x) for x in e[6:]))


def _valid_package_map(m: Any) -> bool:
    return is_str_map(m, lambda v: isinstance(v, list) and all(
        isinstance(x, list) and len(x) == 2 and all(isinstance(y, str) for y in x) for x in v))


def _valid_package_maps(maps: Any) -> bool:
    return isinstance(maps, list) and all(
        isinstance(e, dict) and is_str_map(e.get("stamp"), lambda v: isinstance(v, int))
        and isinstance(e.get("python"), str) and _valid_package_map(e.get("map")) for e in maps)


DYNAMIC_CALLS = frozenset(
    {"__import__", "import_module", "spec_from_file_location", "run_module", "run_path", "load_module"}
)
STDLIB = frozenset(sys.stdlib_module_names) | frozenset(sys.builtin_module_names)


def _strip_docstrings(tree: Any) -> None:
    import ast

    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                if isinstance(body[0].value.value, str):
                    node.body = body[1:] or [ast.Pass()]


def analyse_source(source: bytes, filename: str, module: str, is_package: bool) -> tuple[str, list[str], list[str]]:
    """(digest of the normalised AST, absolute imported module names, dynamic-import sites)."""
    import ast

    try:
        tree = ast.parse(source, filename=filename)
    except SyntaxError as e:
        raise CodeAnalysisError(f"{filename}:{e.lineno}: syntax error: {e.msg}") from None
    package = module if is_package else module.rpartition(".")[0]
    imports: list[str] = []
    dynamic: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imports.extend(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".") if package else []
                if node.level - 1 > len(parts):
                    raise CodeAnalysisError(f"{filename}:{node.lineno}: relative import beyond the top-level package")
                base = ".".join(parts[: len(parts) - (node.level - 1)])
                mod = f"{base}.{node.module}" if node.module and base else (node.module or base)
            else:
                mod = node.module or ""
            if mod:
                imports.append(mod)
            # `from pkg import sub` may name a submodule: keep it as a candidate.
            imports.extend(f"{mod}.{a.name}" if mod else a.name for a in node.names if a.name != "*")
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            if name in DYNAMIC_CALLS:
                arg = node.args[0] if node.args else None
                literal = isinstance(arg, ast.Constant) and isinstance(arg.value, str) and not arg.value.startswith(".")
                if name in ("__import__", "import_module") and literal and len(node.args) == 1:
                    imports.append(arg.value)  # a literal name is as visible as an import statement
                else:
                    dynamic.append(f"{filename}:{node.lineno}: {name}()")
    _strip_docstrings(tree)
    digest = digest_bytes(ast.dump(tree).encode())
    return digest, sorted(set(imports)), dynamic


class CodeClosure:
    """What one stage's code depends on (a plain class: see ``spec.Instance``)."""

    def __init__(self) -> None:
        self.files: dict[str, str] = {}  # project relpath -> AST digest
        self.third_party: set[str] = set()  # top-level import names
        self.dynamic: list[str] = []  # "file:line: call()" sites


class CodeAnalyser:
    """Follows imports from stage modules; caches per-file results by stat."""

    def __init__(self, root: Path, cache_path: Path | None) -> None:
        self.root = root
        self.cache_path = cache_path
        self._cache: dict[str, list] | None = None
        self.dirty = False
        self._resolved: dict[str, list[tuple[str, str, bool]] | None] = {}
        self._root_s = os.fspath(root)
        self._files_seen: dict[str, bool] = {}
        self._dirs_seen: dict[str, bool] = {}
        # per file, once per process: a study's stages share most of their imports (like the
        # closures KeyMaker keeps, this assumes the sources do not change while one command plans)
        self._infos: dict[tuple[str, str], tuple[str, list[str], list[str]]] = {}
        # and what each file's imports lead to: (files to visit, in order; third-party names)
        self._edges: dict[tuple[str, str], tuple[list[tuple[str, str, bool]], set[str]]] = {}
        # whole closures across commands, and the evidence for them: each file's signature as
        # stat-ed before it was read, each looked-up directory's before its first lookup
        self.closures = ClosureCache(root, cache_path.with_name("closures.json") if cache_path else None)

    @property
    def cache(self) -> dict[str, list]:
        if self._cache is None:
            data = read_cache(self.cache_path, lambda d: isinstance(d, dict) and (  # entries: checked in _file_info
                d.get("v") != CODE_CACHE_VERSION or isinstance(d["files"], dict)))
            self._cache = data["files"] if isinstance(data, dict) and data.get("v") == CODE_CACHE_VERSION else {}
        return self._cache

    def save(self) -> None:
        self.closures.save()
        if not self.dirty or self.cache_path is None:
            return
        write_cache(self.cache_path, {"v": CODE_CACHE_VERSION, "files": self.cache})
        self.dirty = False

    def _file_info(self, rel: str, module: str, is_package: bool) -> tuple[str, list[str], list[str]]:
        info = self._infos.get((rel, module))
        if info is None:
            info = self._infos[(rel, module)] = self._read_info(rel, module, is_package)
        return info

    def _read_info(self, rel: str, module: str, is_package: bool) -> tuple[str, list[str], list[str]]:
        full = os.path.join(self.root, rel)
        st = os.stat(full)
        self.closures.note_read(rel, st)
        e = self.cache.get(rel)
        if e is not None and not _valid_code_entry(e):
            warn(self.cache_path or rel, "damaged cache entry discarded; re-analysing")
            e = None
        if (e is not None and e[0] == st.st_size and e[1] == st.st_mtime_ns and e[2] == st.st_ino
                and e[3] == st.st_ctime_ns and e[4] == module):
            return e[5], e[6], e[7]
        with open(full, "rb") as f:
            src = f.read()
        if rel.endswith(".py"):
            info = analyse_source(src, rel, module, is_package)
        else:  # compiled extension inside the project: hash its bytes
            info = (digest_bytes(src), [], [])
        if settled(st):
            self.cache[rel] = [st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns, module, *info]
            self.dirty = True
        return info

    def _isfile(self, rel: str) -> bool:
        r = self._files_seen.get(rel)
        if r is None:
            self.closures.note_lookup(os.path.dirname(rel))  # the evidence for this answer, taken first
            r = self._files_seen[rel] = os.path.isfile(os.path.join(self._root_s, rel))
        return r

    def _isdir(self, rel: str) -> bool:
        r = self._dirs_seen.get(rel)
        if r is None:
            self.closures.note_lookup(os.path.dirname(rel))
            r = self._dirs_seen[rel] = os.path.isdir(os.path.join(self._root_s, rel))
        return r

    def resolve(self, module: str) -> list[tuple[str, str, bool]] | None:
        """Project files executed by ``import module``: [(relpath, module, is_pkg)], or None if not a project module."""
        if module in self._resolved:
            return self._resolved[module]
        # plain strings, not pathlib: this runs thousands of times per command (every import of every file)
        parts = module.split(".")
        files: list[tuple[str, str, bool]] = []
        d = ""
        result: list[tuple[str, str, bool]] | None = None
        for i, p in enumerate(parts):
            name = ".".join(parts[: i + 1])
            pkg = f"{d}{p}"
            if self._isfile(f"{pkg}/__init__.py"):
                files.append((f"{pkg}/__init__.py", name, True))
                d = pkg + "/"
                if i == len(parts) - 1:
                    result = files
            elif i == len(parts) - 1 and self._isfile(f"{pkg}.py"):
                files.append((f"{pkg}.py", name, False))
                result = files
            elif i < len(parts) - 1 and self._isdir(pkg):
                d = pkg + "/"  # namespace package directory
            else:
                break
        self._resolved[module] = result
        return result

    def closure(self, entry_rel: str, extra_modules: list[str] = ()) -> CodeClosure:
        """Follow imports from ``entry_rel`` (a path under the root) and ``extra_modules``
        (remembered across commands: `palmcast.engine.closurecache`)."""
        out = CodeClosure()
        ck = self.closures.key(entry_rel, extra_modules)
        hit = self.closures.get(ck)
        if hit is not None:
            out.files, third_party, out.dynamic = hit
            out.third_party = set(third_party)
            return out
        entry_path = Path(entry_rel)
        if not (self.root / entry_path).is_file():
            raise CodeAnalysisError(f"{entry_rel}: stage module not found under {self.root}")
        mod = ".".join(entry_path.with_suffix("").parts)
        todo: list[tuple[str, str, bool]] = []
        parent = self.resolve(mod.rpartition(".")[0]) if "." in mod else []
        todo.extend(parent or [])
        todo.append((entry_path.as_posix(), mod, False))
        for m in extra_modules:
            self._follow(m, todo, out)
        seen: set[str] = set()
        while todo:
            rel, name, is_pkg = todo.pop()
            if rel in seen:
                continue
            seen.add(rel)
            digest, imports, dynamic = self._file_info(rel, name, is_pkg)
            out.files[rel] = digest
            out.dynamic.extend(dynamic)
            edges = self._edges.get((rel, name))
            if edges is None:  # each file's imports are followed once per process, not once per stage
                succ: list[tuple[str, str, bool]] = []
                found = CodeClosure()
                for imp in imports:
                    self._follow(imp, succ, found)
                edges = self._edges[(rel, name)] = (succ, found.third_party)
            todo.extend(edges[0])
            out.third_party |= edges[1]
        self.closures.put(ck, out.files, out.third_party, out.dynamic, RACY_NS)
        return out

    def _follow(self, imp: str, todo: list[tuple[str, str, bool]], out: CodeClosure) -> None:
        top = imp.partition(".")[0]
        files = self.resolve(imp)
        if files is not None:
            todo.extend(files)
            return
        if self.resolve(top) is not None or self._isdir(top):
            # `from pkg import name` where name is an attribute, not a submodule:
            # the longest resolvable prefix is already queued by its own entry.
            prefix = imp
            while "." in prefix:
                prefix = prefix.rpartition(".")[0]
                files = self.resolve(prefix)
                if files is not None:
                    todo.extend(files)
                    return
            return
        if top in STDLIB or top == "__future__":
            return
        out.third_party.add(top)


class PackageIndex:
    """Top-level import name -> installed distributions and versions.

    Built with ``importlib.metadata.packages_distributions()`` (about 0.2 s),
    cached in a JSON file and reused while the mtimes of the ``sys.path``
    directories are unchanged (installing, removing or upgrading a
    distribution adds or renames its ``.dist-info`` directory, which changes
    the mtime of the directory holding it). The file keeps the maps of the last
    ``KEEP`` distinct ``sys.path`` stamps: ``palmcast`` (the script's directory
    first on ``sys.path``), ``python -m palmcast.engine`` and the tests see
    different paths, and one slot made each of them rebuild after the other.
    """

    KEEP = 4

    def __init__(self, cache_path: Path | None, exclude: set[str]) -> None:
        self.cache_path = cache_path
        self.exclude = exclude
        self._map: dict[str, list[list[str]]] | None = None

    def _path_stamp(self) -> dict[str, int]:
        stamp: dict[str, int] = {}
        for p in sys.path:
            if not p or os.path.abspath(p) in self.exclude:
                continue
            try:
                stamp[p] = os.stat(p).st_mtime_ns
            except OSError:
                stamp[p] = -1
        return stamp

    @property
    def map(self) -> dict[str, list[list[str]]]:
        if self._map is not None:
            return self._map
        stamp = self._path_stamp()
        data = read_cache(self.cache_path, lambda d: isinstance(d, dict) and (d.get("v") != 2 or _valid_package_maps(d.get("maps"))))
        kept = data["maps"] if isinstance(data, dict) and data.get("v") == 2 else []
        for e in kept:
            if e["stamp"] == stamp and e["python"] == sys.version:
                self._map = e["map"]
                return self._map
        import importlib.metadata as md

        versions: dict[str, str] = {}
        for dist in md.distributions():
            name = dist.metadata["Name"]
            if name and name not in versions:
                versions[name] = dist.version
        m: dict[str, list[list[str]]] = {}
        for top, dists in md.packages_distributions().items():
            m[top] = sorted({(d, versions.get(d, "?")) for d in dists})  # type: ignore[assignment]
        self._map = {k: [list(x) for x in v] for k, v in m.items()}
        mine = {"stamp": stamp, "python": sys.version, "map": self._map}
        write_cache(self.cache_path, {"v": 2, "maps": [mine, *kept[: self.KEEP - 1]]})
        return self._map

    def versions(self, tops: set[str]) -> dict[str, str]:
        """``{distribution: version}`` for the given top-level names (``<name>: unknown`` if none)."""
        out: dict[str, str] = {}
        for t in sorted(tops):
            dists = self.map.get(t)
            if not dists:
                out[f"import:{t}"] = "not-installed-or-unversioned"
                continue
            for d, v in dists:
                out[d] = v
        return out
