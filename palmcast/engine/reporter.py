"""Progress output of a run: timestamped lines in a log, or a rich live view on a terminal.

Both show each running unit's own progress (what its stage counts with
``ctx.progress``, read from the file its worker writes, see ``progress.py``):
the plain reporter as a line per running unit at least every ``interval``
seconds (``12:03:10 synthesize#shard-0-of-2 clips 40/100, 2.1/s, ETA 1m20s``;
``PALMCAST_PROGRESS_EVERY`` sets it), the rich one as a bar per unit with
rate and ETA. At the end both print a table of every stage: built or reused,
wall time, key prefix.
"""

from __future__ import annotations

import _thread
import os
import sys
import time
from typing import TYPE_CHECKING, Any, TextIO

if TYPE_CHECKING:
    from palmcast.engine.progress import Snapshot

# progress.py is imported where a unit's progress is read: it defines a dataclass, and a no-op
# run must not import dataclasses (inspect, ast, dis). It stays a dataclass: it is in the code
# closure of every stage (palmcast.engine -> context -> progress), so editing it changes their keys.

DEFAULT_INTERVAL_S = 30.0
KEY_PREFIX = 12


def interval_from_env() -> float:
    """Seconds between progress lines in a log (``PALMCAST_PROGRESS_EVERY``, default 30)."""
    try:
        v = float(os.environ.get("PALMCAST_PROGRESS_EVERY", DEFAULT_INTERVAL_S))
    except ValueError:
        return DEFAULT_INTERVAL_S
    return v if v > 0 else DEFAULT_INTERVAL_S


def summary_rows(record: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """One row per stage of a run record: name, action (built, reused, ...), wall time, key prefix."""
    rows = []
    for name, a in record["stages"].items():
        wall = f"{a['duration_s']:.1f} s" if a.get("duration_s") is not None else "-"
        rows.append((name, str(a["action"]), wall, str(a.get("key", ""))[:KEY_PREFIX]))
    return rows


def summary_table(record: dict[str, Any]) -> list[str]:
    """``summary_rows`` as aligned text lines under a header."""
    rows = [("stage", "action", "wall", "key"), *summary_rows(record)]
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    return [f"{r[0]:<{widths[0]}}  {r[1]:<{widths[1]}}  {r[2]:>{widths[2]}}  {r[3]}".rstrip() for r in rows]


class PlainReporter:
    """One timestamped line per event (logs, CI, --json runs), plus progress every ``interval`` s."""

    def __init__(self, stream: TextIO | None = None, quiet: bool = False, interval: float | None = None) -> None:
        self.out = stream or sys.stdout
        self.quiet = quiet
        self.interval = interval_from_env() if interval is None else interval
        self.running: dict[str, tuple[Any, float]] = {}  # unit id -> (unit, monotonic start)
        self._lock = _thread.RLock()  # not threading: a no-op run starts no thread and need not import it
        self._said: dict[str, float] = {}  # unit id -> when its last progress line was printed
        self._stop: Any = None  # threading.Event, made with the progress thread
        self._thread: Any = None

    # ------------------------------------------------------------ lines

    def clock(self) -> str:
        """The time each line starts with (a no-op run's stamp records its lines with a stand-in)."""
        return time.strftime("%H:%M:%S")

    def line(self, text: str) -> None:
        if not self.quiet:
            with self._lock:
                print(f"{self.clock()} {text}", file=self.out, flush=True)

    def reused(self, name: str, reason: str) -> None:
        self.line(f"reused   {name}  ({reason})")

    def planned(self, name: str, reason: str) -> None:
        self.line(f"run      {name}  ({reason})")

    def start(self, unit: Any, reason: str) -> None:
        self.line(f"running  {unit.id}  ({reason})")
        with self._lock:
            self.running[unit.id] = (unit, time.monotonic())
            self._said[unit.id] = time.monotonic()
        self._watch()

    def skipped(self, unit: Any) -> None:
        self.line(f"skipped  {unit.id}  ({unit.error})")

    def finish(self, unit: Any, tail: str) -> None:
        with self._lock:
            self.running.pop(unit.id, None)
        if unit.status == "failed":  # the error itself is said once, on stderr, when the run ends
            self.line(f"FAILED   {unit.id}  {unit.duration:.2f} s")
        elif unit.status == "reused":
            self.line(f"reused   {unit.id}  (built by a concurrent run)")
        else:
            self.line(f"{unit.status:<8} {unit.id}  {unit.duration:.2f} s")

    def table(self, record: dict[str, Any]) -> None:
        """The end-of-run table (every stage of ``record``)."""
        if self.quiet:
            return
        with self._lock:
            for row in summary_table(record):
                print(row, file=self.out, flush=True)

    def close(self) -> None:
        if self._stop is not None:
            self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None

    # ------------------------------------------------------------ progress

    def snapshot(self, unit: Any) -> Snapshot | None:
        from palmcast.engine.progress import progress_path, read

        return read(progress_path(unit.log)) if getattr(unit, "log", "") else None

    def _watch(self) -> None:
        if self._thread is None and not self.quiet:
            import threading

            self._stop = threading.Event()
            self._thread = threading.Thread(target=self._loop, name="palmcast-progress", daemon=True)
            self._thread.start()

    def _loop(self) -> None:
        while not self._stop.wait(self.poll_s()):
            try:
                self.tick()
            except Exception:  # noqa: BLE001 - showing progress must never break a run
                pass

    def poll_s(self) -> float:
        return min(1.0, self.interval / 4)

    def tick(self) -> None:
        """Print a progress line for each running unit whose last one is ``interval`` old."""
        now_m, now = time.monotonic(), time.time()
        with self._lock:
            due = [(uid, u, t0) for uid, (u, t0) in self.running.items() if now_m - self._said.get(uid, t0) >= self.interval]
            for uid, _, _ in due:
                self._said[uid] = now_m
        from palmcast.engine.progress import describe, duration

        for uid, u, t0 in due:
            snap = self.snapshot(u)
            what = describe(snap, now) if snap is not None else "running"
            self.line(f"{uid} {what} ({duration(now_m - t0)} elapsed)")


class RichReporter(PlainReporter):
    """A live view: a bar over the units and one per running unit (its count, rate, ETA)."""

    def __init__(self, total: int) -> None:
        super().__init__()
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            SpinnerColumn,
            TextColumn,
            TimeElapsedColumn,
        )

        self.console = Console()
        self.progress = Progress(
            SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"), TimeElapsedColumn(),
            console=self.console, transient=True,
        )
        self.task = self.progress.add_task("stages", total=max(total, 1), info="")
        self.bars: dict[str, Any] = {}  # unit id -> rich task id
        self.progress.start()

    def line(self, text: str) -> None:
        style = "red" if text.startswith("FAILED") else "green" if text.startswith("built") else "dim" if text.startswith("reused") else None
        self.console.print(text, style=style, highlight=False, markup=False)

    def table(self, record: dict[str, Any]) -> None:
        from rich.table import Table

        t = Table(box=None, pad_edge=False, header_style="bold")
        for col, just in (("stage", "left"), ("action", "left"), ("wall", "right"), ("key", "left")):
            t.add_column(col, justify=just)  # type: ignore[arg-type]
        for row in summary_rows(record):
            t.add_row(*row)
        self.console.print(t)

    def start(self, unit: Any, reason: str) -> None:
        super().start(unit, reason)
        with self._lock:
            self.bars[unit.id] = self.progress.add_task(unit.id, total=None, info="")

    def finish(self, unit: Any, tail: str) -> None:
        super().finish(unit, tail)
        with self._lock:
            bar = self.bars.pop(unit.id, None)
        if bar is not None:
            self.progress.remove_task(bar)
        self.progress.advance(self.task)

    def skipped(self, unit: Any) -> None:
        super().skipped(unit)
        self.progress.advance(self.task)

    def poll_s(self) -> float:
        return 0.25

    def tick(self) -> None:
        now = time.time()
        with self._lock:
            live = [(uid, u, self.bars.get(uid)) for uid, (u, _) in self.running.items()]
        from palmcast.engine.progress import describe

        for uid, u, bar in live:
            snap = self.snapshot(u)
            if bar is None or snap is None:
                continue
            info = describe(snap, now).split(", ", 1)[1] if ", " in describe(snap, now) else ""
            self.progress.update(bar, description=f"{uid} {snap.label}", total=snap.total, completed=snap.done, info=info)

    def close(self) -> None:
        super().close()
        self.progress.stop()
