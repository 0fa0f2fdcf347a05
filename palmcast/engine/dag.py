"""The stage graph as text or as a Mermaid flowchart."""

from __future__ import annotations

from palmcast.engine.spec import Plan


def text(plan: Plan) -> str:
    """One line per instance in topological order: ``stage <- inputs``."""
    lines = []
    for n, inst in plan.instances.items():
        srcs = [f"{r.stage}.{r.output}" if r.stage else r.path for r in inst.inputs.values()]
        extra = f"  [{inst.shards} shards]" if inst.shards else ""
        lines.append(f"{n}{extra}" + (f"  <- {', '.join(s for s in srcs if s)}" if srcs else ""))
    return "\n".join(lines)


def mermaid(plan: Plan) -> str:
    """``flowchart TD`` with one node per instance and one edge per stage input."""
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
    return "\n".join(lines)
