"""Which paths a pipeline.yaml may name: one rule for entries, deps, inputs and publish.

Every path is relative to the project root, in normal form, with no ``..``
component. Data that the stages read (external ``inputs`` and ``deps``) may also
be absolute: a dataset mounted elsewhere is read, never executed. Code
(``entry``) must lie inside the project, also after following symlinks, because
it runs. Publish destinations must lie strictly below one of the spec's
``publish_roots`` (default ``[reports]``), and a publish root may not hold the
store, the run records, the caches, git's files, the spec, stage code, deps or
data.
"""

from __future__ import annotations

import os
import posixpath

RESERVED = frozenset({"artifacts", "runs", ".palmcast", ".git", "data"})
DEFAULT_PUBLISH_ROOTS = ("reports",)


def path_problem(value: str, absolute_ok: bool) -> str | None:
    """Why ``value`` is not an acceptable spec path (None when it is)."""
    if not value:
        return "an empty path"
    if "\0" in value:
        return "a NUL byte in the path"
    if value.startswith("/") and not absolute_ok:
        return f"{value!r} is absolute; write a path relative to the project root"
    if ".." in value.split("/"):
        return f"{value!r} contains '..'; paths must stay inside the project" + (" (or be absolute)" if absolute_ok else "")
    return None


def inside(root: str, path: str) -> bool:
    """Whether ``path`` (absolute) is ``root`` or below it, after resolving symlinks."""
    r, p = os.path.realpath(root), os.path.realpath(path)
    return p == r or p.startswith(r.rstrip("/") + "/")


def publish_root_problem(root: str, claimed: set[str]) -> str | None:
    """Why ``root`` may not be a publish root; ``claimed`` holds the first path component
    of every stage entry, deps path and data input (publishing there would overwrite them)."""
    p = path_problem(root, absolute_ok=False)
    if p:
        return p
    norm = posixpath.normpath(root)
    top = norm.split("/")[0]
    if norm in (".", "") or top in RESERVED or top in claimed or top == "pipeline.yaml":
        return (f"{root!r} may not be a publish root (it would overwrite the spec, code, data or the store); "
                "use a directory of its own such as reports")
    return None


def publish_problem(dest: str, roots: list[str]) -> str | None:
    """Why ``dest`` (after substitution) is not a valid publish destination."""
    p = path_problem(dest, absolute_ok=False)
    if p:
        return p + "; expected a relative path below " + " or ".join(f"{r}/" for r in roots)
    norm = posixpath.normpath(dest)
    for r in roots:
        rn = posixpath.normpath(r)
        if norm.startswith(rn + "/"):
            return None
    return (f"{dest!r} is outside the publish roots ({', '.join(f'{r}/' for r in roots)}); "
            "publish below one of them, or add a root under publish_roots:")
