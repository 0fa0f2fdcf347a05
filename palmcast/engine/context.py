"""What a stage function sees: the contract between the engine and `stages/`.

A stage module `stages/<name>.py` exposes ``run(ctx: StageContext) -> None``
(and, when the stage is sharded, ``merge(ctx: StageContext) -> None``).
It reads only ``ctx.inputs`` and writes only ``ctx.outputs``; the engine
hashes, publishes and records everything else.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class Shard:
    """This call's slice of a sharded stage: shard ``index`` of ``count``."""

    index: int
    count: int

    def take(self, items: list[T]) -> list[T]:
        """The items this shard owns (round-robin, so shards stay balanced)."""
        return items[self.index :: self.count]


@dataclass
class StageContext:
    """Paths and parameters of one stage instance (e.g. ``train[goal]``).

    - ``params``: the resolved parameter subtree (plain JSON types).
    - ``inputs``: input name -> path (a file or a directory), read-only.
    - ``outputs``: output name -> path to create (the engine makes the parent;
      a directory output must be created by the stage, or pre-exists empty).
    - ``shard``: set while a sharded stage runs one shard; ``None`` otherwise
      (also during ``merge``).
    - ``shard_outputs``: during ``merge``, one ``{name: path}`` per shard, in
      shard order.
    - ``variant``: the foreach value for expanded stages (e.g. ``"goal"``), or None.
    - ``input_keys``: input name -> the store key of the upstream artifact it comes
      from, or None for an external file (so no stage parses the store's layout).
    - ``input_params``: input name -> the resolved parameters of the upstream stage
      instance that built it, or None for an external file.
    """

    name: str
    params: dict[str, Any]
    inputs: dict[str, Path]
    outputs: dict[str, Path]
    workdir: Path
    shard: Shard | None = None
    shard_outputs: list[dict[str, Path]] = field(default_factory=list)
    variant: Any = None
    input_keys: dict[str, str | None] = field(default_factory=dict)
    input_params: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    log: logging.Logger = field(default_factory=lambda: logging.getLogger("palmcast.stage"))
    show_progress: bool = True

    def log_metrics(self, **values: Any) -> None:
        """Record small scalar results; they go to the manifest (`palmcast show`)."""
        json.dumps(values)  # fail early on values the manifest could not hold
        self.metrics.update(values)

    def progress(self, items: Iterable[T], total: int | None = None, desc: str = "") -> Iterator[T]:
        """Iterate with a progress bar (rich) when the engine shows progress."""
        if not self.show_progress:
            yield from items
            return
        from rich.progress import track

        yield from track(items, total=total, description=desc or self.name, transient=True)
