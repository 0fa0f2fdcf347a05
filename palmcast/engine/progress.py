"""A stage's own progress, from the worker that runs it to the reporter that shows it.

A worker's stdout and stderr go to the unit's log, so a stage's ``ctx.progress(...)``
cannot draw on the terminal. Instead the worker writes the latest count to a small
JSON file beside the log (``<log>.progress``, replaced atomically, at most a few
times a second), and the reporter in the runner reads the files of the units that
are running. A file rather than the result pipe, so any executor that shares the
project's disk (fork, subprocess, a local Ray worker) carries progress the same way.

The rate is done / (now - started) over the current bar, and the ETA is the
remaining count at that rate: simple, and honest for the stages that report
(roughly uniform items such as clips, trials, views).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")

SUFFIX = ".progress"
WRITE_EVERY_S = 0.25  # a bar of many quick items must not turn into many file writes


def progress_path(log: str | os.PathLike[str]) -> Path:
    """Where the worker of the unit logging to ``log`` writes its progress."""
    return Path(os.fspath(log) + SUFFIX)


@dataclass(frozen=True)
class Snapshot:
    """One bar of one unit: ``done`` of ``total`` items called ``label`` since ``started`` (epoch s)."""

    label: str
    done: int
    total: int | None
    started: float
    updated: float

    def rate(self, now: float) -> float | None:
        """Items per second over the bar so far (None before the first item)."""
        dt = max(now - self.started, 1e-9)
        return self.done / dt if self.done > 0 else None

    def eta(self, now: float) -> float | None:
        """Seconds left at the rate so far (None when unknown)."""
        r = self.rate(now)
        if r is None or self.total is None:
            return None
        return max(self.total - self.done, 0) / r


def duration(seconds: float) -> str:
    """``45s``, ``1m20s``, ``2h03m``: short enough for a progress line."""
    s = max(0, round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


def describe(snap: Snapshot, now: float) -> str:
    """``clips 40/100, 2.0/s, ETA 1m20s`` (the parts that are known)."""
    count = f"{snap.done}/{snap.total}" if snap.total is not None else f"{snap.done}"
    parts = [f"{snap.label} {count}"]
    r = snap.rate(now)
    if r is not None:
        parts.append(f"{r:.3g}/s" if r >= 1 else f"{1 / r:.3g} s each")
    eta = snap.eta(now)
    if eta is not None and snap.total is not None and snap.done < snap.total:
        parts.append(f"ETA {duration(eta)}")
    return ", ".join(parts)


class ProgressWriter:
    """Writes one unit's progress file (in the worker)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._last = 0.0

    def write(self, snap: Snapshot, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < WRITE_EVERY_S:
            return
        self._last = now
        tmp = self.path.with_name(self.path.name + f".{os.getpid()}.tmp")
        try:
            tmp.write_text(json.dumps(snap.__dict__))
            os.replace(tmp, self.path)
        except OSError:  # progress is a courtesy: never fail a build over it
            pass

    def track(self, items: Iterable[T], total: int | None, label: str) -> Iterator[T]:
        """Yield ``items``, recording how many have been consumed."""
        if total is None and hasattr(items, "__len__"):
            total = len(items)  # type: ignore[arg-type]
        started = time.time()
        done = 0
        self.write(Snapshot(label, 0, total, started, started), force=True)
        for item in items:
            yield item
            done += 1
            self.write(Snapshot(label, done, total, started, time.time()), force=done == total)
        self.write(Snapshot(label, done, total, started, time.time()), force=True)


def read(path: Path) -> Snapshot | None:
    """The latest snapshot in ``path``, or None when there is none (yet) or it is unreadable."""
    try:
        d = json.loads(path.read_text())
        return Snapshot(str(d["label"]), int(d["done"]), None if d["total"] is None else int(d["total"]), float(d["started"]), float(d["updated"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None
