"""The contract between the runner and what executes its units.

The runner decides what to build and in which order; an executor only starts
units and says when they end. ``runner.LocalExecutor`` (the default) runs each
unit in a worker process on this machine; ``ray_executor.RayExecutor`` runs
each as a Ray task on a cluster. Both build a unit with ``worker.serve``, so
the key lock, the atomic publication and the manifest are the same, and they
hand back the worker's result line exactly as it wrote it.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

from palmcast.engine.resources import Resources


class Done(NamedTuple):  # not a dataclass: importing dataclasses (inspect, ast, dis) costs a no-op run about 30 ms
    """A unit that ended: the worker's exit code and output (its last line is the result JSON).

    ``lost`` is set instead when no worker outcome exists (the worker or its node died and
    the retries ran out); the runner then reports the unit failed with that reason.
    """

    uid: str
    rc: int
    out: bytes
    lost: str = ""


class Executor(Protocol):
    name: str

    def check(self, needs: dict[str, Resources]) -> None:
        """Before any unit starts: raise ``ExecutorError`` (one line) if a stage cannot be placed."""

    def capacity(self) -> int:
        """How many units may be in flight at once."""

    def submit(self, uid: str, job: dict[str, Any], env: dict[str, str], resources: Resources) -> None:
        """Start building ``job``; ``env`` is the worker environment the runner would give locally."""

    def in_flight(self) -> int:
        """Units submitted and not yet returned by ``wait``."""

    def wait(self, timeout: float) -> list[Done]:
        """Units that ended within ``timeout`` seconds (possibly none)."""

    def cancel(self) -> list[str]:
        """Stop every unit in flight (they remove their temporary builds when they can); their ids."""

    def close(self) -> None:
        """Release what the executor holds (processes, a cluster connection)."""
