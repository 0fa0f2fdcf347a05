"""Progress output of a run: plain lines, or a rich live view on a terminal."""

from __future__ import annotations

import sys
from typing import Any, TextIO


class PlainReporter:
    """One line per event (logs, CI, --json runs)."""

    def __init__(self, stream: TextIO | None = None, quiet: bool = False) -> None:
        self.out = stream or sys.stdout
        self.quiet = quiet

    def line(self, text: str) -> None:
        if not self.quiet:
            print(text, file=self.out, flush=True)

    def reused(self, name: str, reason: str) -> None:
        self.line(f"reused   {name}  ({reason})")

    def planned(self, name: str, reason: str) -> None:
        self.line(f"run      {name}  ({reason})")

    def start(self, unit: Any, reason: str) -> None:
        self.line(f"running  {unit.id}  ({reason})")

    def skipped(self, unit: Any) -> None:
        self.line(f"skipped  {unit.id}  ({unit.error})")

    def finish(self, unit: Any, tail: str) -> None:
        if unit.status == "failed":  # the error itself is said once, on stderr, when the run ends
            self.line(f"FAILED   {unit.id}  {unit.duration:.2f} s")
        elif unit.status == "reused":
            self.line(f"reused   {unit.id}  (built by a concurrent run)")
        else:
            self.line(f"{unit.status:<8} {unit.id}  {unit.duration:.2f} s")

    def close(self) -> None:
        pass


class RichReporter(PlainReporter):
    """A live progress bar over the units, with the same lines printed above it."""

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
            SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
            console=self.console, transient=True,
        )
        self.task = self.progress.add_task("stages", total=max(total, 1))
        self.running: set[str] = set()
        self.progress.start()

    def line(self, text: str) -> None:
        style = "red" if text.startswith("FAILED") else "green" if text.startswith("built") else "dim" if text.startswith("reused") else None
        self.console.print(text, style=style, highlight=False, markup=False)

    def _desc(self) -> None:
        self.progress.update(self.task, description=", ".join(sorted(self.running))[:60] or "stages")

    def start(self, unit: Any, reason: str) -> None:
        super().start(unit, reason)
        self.running.add(unit.id)
        self._desc()

    def finish(self, unit: Any, tail: str) -> None:
        super().finish(unit, tail)
        self.running.discard(unit.id)
        self.progress.advance(self.task)
        self._desc()

    def skipped(self, unit: Any) -> None:
        super().skipped(unit)
        self.progress.advance(self.task)

    def close(self) -> None:
        self.progress.stop()
