"""The stage graph as text or as a Mermaid flowchart, each stage marked up to date or stale."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from palmcast.engine.spec import Plan

if TYPE_CHECKING:
    from palmcast.engine.project import Project

# Mermaid classes for the node states (a reader of the rendered chart sees green / red)
CLASS_DEFS = {
    "fresh": "fill:#e3f4e1,stroke:#2e7d32,color:#1b3d1c",
    "stale": "fill:#fde2e1,stroke:#c0392b,color:#5a1a14",
}


def states(plan: Plan, project: Project) -> dict[str, dict[str, Any]]:
    """``{instance: {"state": "up-to-date"|"stale", "causes": [...]}}`` as ``palmcast status`` sees it."""
    from palmcast.engine.explain import explain_all

    keyed = project.keymaker.keys(plan)
    report = explain_all(plan, keyed, project.store)
    project.save_caches()
    return report


def _mark(state: dict[str, Any] | None) -> str:
    if state is None:
        return ""
    if state["state"] == "up-to-date":
        return "  (up to date)"
    return f"  (stale: {state['causes'][0]})" if state.get("causes") else "  (stale)"


def text(plan: Plan, marks: dict[str, dict[str, Any]] | None = None) -> str:
    """One line per instance in topological order: ``stage <- inputs  (up to date | stale: cause)``."""
    lines = []
    for n, inst in plan.instances.items():
        srcs = [f"{r.stage}.{r.output}" if r.stage else r.path for r in inst.inputs.values()]
        extra = f"  [{inst.shards} shards]" if inst.shards else ""
        edge = f"  <- {', '.join(s for s in srcs if s)}" if srcs else ""
        lines.append(f"{n}{extra}{edge}{_mark((marks or {}).get(n))}")
    return "\n".join(lines)


def mermaid(plan: Plan, marks: dict[str, dict[str, Any]] | None = None) -> str:
    """``flowchart TD`` with one node per instance and one edge per stage input; with ``marks``,
    nodes get class ``fresh`` (up to date) or ``stale``."""
    ids = {n: f"s{i}" for i, n in enumerate(plan.instances)}
    lines = ["flowchart TD"]
    for n in plan.instances:
        lines.append(f'  {ids[n]}["{n}"]')
    ext: dict[str, str] = {}
    for n, inst in plan.instances.items():
        for name, r in inst.inputs.items():
            if r.stage:
                lines.append(f"  {ids[r.stage]} -->|{r.output}| {ids[n]}")
            elif r.path:
                if r.path not in ext:
                    ext[r.path] = f"d{len(ext)}"
                    lines.append(f'  {ext[r.path]}[("{r.path}")]')
                lines.append(f"  {ext[r.path]} -->|{name}| {ids[n]}")
    if marks:
        for cls, style in CLASS_DEFS.items():
            lines.append(f"  classDef {cls} {style}")
        for cls, state in (("fresh", "up-to-date"), ("stale", "stale")):
            members = [ids[n] for n in plan.instances if n in marks and marks[n]["state"] == state]
            if members:
                lines.append(f"  class {','.join(members)} {cls}")
    return "\n".join(lines)
