"""What one unit of a stage needs from the machine that runs it (``resources:`` in pipeline.yaml).

The local executor runs ``-j`` units at once whatever they declare; the Ray
executor reserves these amounts for each unit's task, so Ray places it on a
node that has them (GPU stages only on GPU nodes) and runs no more at once
than the nodes hold. ``feasible`` is the planning-time check that every
stage fits on at least one node, so a GPU stage on a cluster without GPUs is
refused with one line instead of waiting forever.
"""

from __future__ import annotations

from typing import Any, NamedTuple

GIB = 1024**3


class Resources(NamedTuple):  # not a dataclass: importing dataclasses (inspect, ast, dis) costs a no-op run about 30 ms
    """CPUs, GPUs (fractions allowed, as in Ray) and memory in GiB (0: no reservation) per unit."""

    cpus: float = 1.0
    gpus: float = 0.0
    memory_gb: float = 0.0

    @classmethod
    def from_spec(cls, data: dict[str, Any] | None) -> Resources:
        """From the validated ``resources:`` mapping of a stage (absent keys keep the defaults)."""
        return cls(**{k: float(v) for k, v in (data or {}).items() if v is not None})

    def ray_options(self) -> dict[str, Any]:
        """The ``.options(...)`` of a Ray task that reserves these resources."""
        opts: dict[str, Any] = {"num_cpus": self.cpus, "num_gpus": self.gpus}
        if self.memory_gb > 0:
            opts["memory"] = int(self.memory_gb * GIB)
        return opts

    def describe(self) -> str:
        parts = [f"{_num(self.cpus)} CPU", f"{_num(self.gpus)} GPU"]
        if self.memory_gb > 0:
            parts.append(f"{_num(self.memory_gb)} GiB memory")
        return ", ".join(parts)


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def node_fits(need: Resources, node: dict[str, float]) -> bool:
    """Whether a node with Ray resources ``node`` (``CPU``, ``GPU``, ``memory`` in bytes) can run ``need``."""
    return (node.get("CPU", 0.0) >= need.cpus and node.get("GPU", 0.0) >= need.gpus
            and node.get("memory", 0.0) >= need.memory_gb * GIB)


def unplaceable(needs: dict[str, Resources], nodes: list[dict[str, float]], where: str) -> str | None:
    """One line naming the first stage no node can run, or None when every stage fits somewhere."""
    for stage, need in needs.items():
        if any(node_fits(need, n) for n in nodes):
            continue
        gpus = sum(n.get("GPU", 0.0) for n in nodes)
        if need.gpus > 0 and gpus == 0:
            why = "it has no GPU"
        else:
            best = max(nodes, key=lambda n: (n.get("GPU", 0.0), n.get("CPU", 0.0)), default={})
            why = f"its largest node has {Resources(best.get('CPU', 0.0), best.get('GPU', 0.0), best.get('memory', 0.0) / GIB).describe()}"
        return (f"stage {stage} needs {need.describe()} per unit (resources: in pipeline.yaml) but the Ray cluster "
                f"{where} cannot place it: {why}; lower the stage's resources or add a node that has them")
    return None
