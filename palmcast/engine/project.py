"""A project: its root (the directory holding pipeline.yaml), store, caches and plan."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from palmcast.engine.errors import UsageError
from palmcast.engine.fastpath import SPEC_FILE
from palmcast.engine.fastpath import find_root as walk_up
from palmcast.engine.keys import KeyMaker
from palmcast.engine.resolve import resolve
from palmcast.engine.spec import Plan, Spec, load_spec, suggest
from palmcast.engine.store import Store


def find_root(start: Path) -> Path:
    """The nearest directory from ``start`` upwards that holds pipeline.yaml (as git finds .git);
    the walk is the front door's, so both find the same root."""
    start = start.resolve()
    if not start.is_dir():
        raise UsageError(f"-C {start}: not a directory")
    root = walk_up(os.fspath(start))
    if root is not None:
        return Path(root)
    raise UsageError(f"{start / SPEC_FILE}: no {SPEC_FILE} here or in any directory above; run inside a palmcast project or pass -C DIR")


class Project:
    """A project's root, validated spec, store and caches."""

    def __init__(self, root: Path, spec: Spec, store: Store, cache_dir: Path) -> None:
        self.root = root
        self.spec = spec
        self.store = store
        self.cache_dir = cache_dir
        self._keymaker: KeyMaker | None = None
        # What will build the plans (``local`` or ``ray``), set by ``palmcast run``: a plan is then also
        # refused if a ``device`` parameter asks for a GPU that the builder lacks (params_schema.check_devices).
        # None (status, dag, show, ...): device names are checked, the machine is not.
        self.executor: str | None = None

    @classmethod
    def open(cls, root: Path) -> Project:
        root = root.resolve()
        cache = root / ".palmcast"
        spec = load_spec(root / SPEC_FILE, cache / "spec")
        return cls(root, spec, Store(root, cache), cache)

    def plan(self, profile: str | None, overrides: list[str] | dict[str, Any] = (), name: str | None = None) -> Plan:
        from palmcast.engine.params_schema import check_plan

        if profile is not None:
            self.check_profile(profile)
        plan = resolve(self.spec, profile, overrides, name)
        check_plan(plan, self.cache_dir, self.executor)  # every parameter against its stage's types:, before any work
        return plan

    def check_profile(self, name: str) -> None:
        """A profile asked for on the command line must exist (blamed on --profile, not the file)."""
        if name not in self.spec.profiles:
            raise UsageError(f"--profile {name}: unknown profile '{name}'" + suggest(name, set(self.spec.profiles)))

    @property
    def keymaker(self) -> KeyMaker:
        if self._keymaker is None:
            self._keymaker = KeyMaker(self.root, self.cache_dir)
        return self._keymaker

    def save_caches(self) -> None:
        """Write back what this command learnt (stat, code and damage-check caches)."""
        self.keymaker.save()
        self.store.save()

    def commit(self) -> str | None:
        """The git commit of the work tree (read from .git without running git)."""
        g = self.root / ".git"
        try:
            head = (g / "HEAD").read_text().strip()
            if not head.startswith("ref: "):
                return head
            ref = head[5:]
            p = g / ref
            if p.exists():
                return p.read_text().strip()
            for line in (g / "packed-refs").read_text().splitlines():
                if line.endswith(" " + ref):
                    return line.split()[0]
        except OSError:
            return None
        return None

    def rel(self, p: Path | str) -> str:
        try:
            return os.path.relpath(p, self.root)
        except ValueError:
            return os.fspath(p)
