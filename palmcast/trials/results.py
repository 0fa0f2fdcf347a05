"""The results table `trials.csv`: one row per trial, byte-stable.

Rows are sorted by (method, table, cell, index); floats in the final object
state are rounded to 4 decimals and written as compact JSON with sorted keys,
so the same trials always give the same bytes. Timings never enter the table.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from palmcast.trials.design import COLUMNS, check_row
from palmcast.trials.errors import TrialsError


@dataclass(frozen=True)
class TrialResult:
    """What one trial gives: success, why it failed, what state it reached.

    ``outcome``: the tasks whose success criterion holds at the end, from this
    trial's initial state (e.g. ``("open_bottom_drawer",)``); empty when nothing
    changed plausibly. ``initial_state``/``final_state``: the object's state
    scalars at the start and at the end.
    """

    method: str
    table: str
    cell: str
    index: int
    task: str
    seed: int
    success: bool
    failure_mode: str
    outcome: tuple[str, ...] = ()
    initial_state: Mapping[str, float] = field(default_factory=dict)
    final_state: Mapping[str, float] = field(default_factory=dict)

    def row(self) -> dict[str, str]:
        """The CSV row (all strings)."""
        return {
            "method": self.method,
            "table": self.table,
            "cell": self.cell,
            "index": str(self.index),
            "task": self.task,
            "seed": str(self.seed),
            "success": "1" if self.success else "0",
            "failure_mode": "" if self.success else self.failure_mode,
            "outcome": "+".join(sorted(self.outcome)),
            "initial_state": _state_json(self.initial_state),
            "final_state": _state_json(self.final_state),
        }


def _state_json(state: Mapping[str, Any]) -> str:
    return json.dumps({k: _round(v) for k, v in state.items()}, sort_keys=True, separators=(",", ":"))


def _round(v: Any) -> Any:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return v
    r = round(float(v), 4)
    return 0.0 if r == 0 else r  # no "-0.0"


def _sort_key(row: Mapping[str, str]) -> tuple[str, str, str, int]:
    return (row["method"], row["table"], row["cell"], int(row["index"]))


def to_csv(rows: Iterable[Mapping[str, str]]) -> str:
    """Rows as CSV text with a header, sorted, ``\\n`` line ends."""
    ordered = sorted(rows, key=_sort_key)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in ordered:
        check_row(r)
        w.writerow({c: r[c] for c in COLUMNS})
    return buf.getvalue()


def write_csv(path: Path, results: Iterable[TrialResult | Mapping[str, str]]) -> None:
    """Write results (TrialResult or row dicts) to ``path``."""
    rows = [r.row() if isinstance(r, TrialResult) else dict(r) for r in results]
    Path(path).write_text(to_csv(rows), encoding="utf-8")


def read_csv(path: Path) -> list[dict[str, str]]:
    """Read and validate a trials.csv; rows as string dicts."""
    path = Path(path)
    if not path.is_file():
        raise TrialsError(f"{path}: trials table not found")
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise TrialsError(f"{path}: header {reader.fieldnames}; expected {list(COLUMNS)}")
        rows = list(reader)
    for i, r in enumerate(rows):
        try:
            check_row(r)
        except TrialsError as e:
            raise TrialsError(f"{path}: row {i + 2}: {e}") from None
    return rows


def state(row: Mapping[str, str], which: str = "final") -> dict[str, Any]:
    """The decoded ``initial`` or ``final`` object state of a results row."""
    text = row[f"{which}_state"]
    return json.loads(text) if text else {}


def outcome(row: Mapping[str, str]) -> tuple[str, ...]:
    """The decoded outcome tasks of a results row."""
    return tuple(t for t in row["outcome"].split("+") if t)


def merge_csvs(paths: Iterable[Path], out: Path) -> int:
    """Concatenate shard tables into one sorted table; returns the row count.

    Two rows for the same (method, table, cell, index) are an error: shards overlap.
    """
    rows: list[dict[str, str]] = []
    for p in paths:
        rows.extend(read_csv(p))
    seen: set[tuple[str, str, str, int]] = set()
    for r in rows:
        k = _sort_key(r)
        if k in seen:
            raise TrialsError(f"{out}: trial {k} appears in two shards; shards must not overlap")
        seen.add(k)
    Path(out).write_text(to_csv(rows), encoding="utf-8")
    return len(rows)


def cell_metrics(rows: Iterable[Mapping[str, str]]) -> dict[str, int | str]:
    """Stage metrics of a results table: successes and trials per cell, per table and in total.

    Keys ``<table>.<cell>.successes`` / ``<table>.<cell>.trials``, ``<table>.successes`` /
    ``<table>.trials`` and ``successes`` / ``trials``: the engine reads every such pair
    as a success rate k/n (``palmcast runs``, ``palmcast diff``). Beside each pair,
    ``….outcomes`` holds every trial's success as ``0``/``1`` in table order and ``….scenes``
    a digest of which scenes those were (table, cell, index, seed, task): two runs whose
    digests agree ran the same scenes, and ``palmcast diff`` tests them pair by pair.
    """
    counts: dict[str, list[int]] = {}
    scenes: dict[str, Any] = {}

    def add(prefix: str, ok: bool, scene: str) -> None:
        counts.setdefault(prefix, []).append(int(ok))
        scenes.setdefault(prefix, hashlib.blake2b(digest_size=8)).update(scene.encode() + b"\n")

    for r in sorted(rows, key=_sort_key):
        ok = r["success"] == "1"
        scene = "/".join((r["table"], r["cell"], r["index"], r["seed"], r["task"]))
        add(f"{r['table']}.{r['cell']}.", ok, scene)
        add(f"{r['table']}.", ok, scene)
        add("", ok, scene)
    out: dict[str, int | str] = {}
    for prefix, oks in counts.items():
        out[prefix + "successes"] = sum(oks)
        out[prefix + "trials"] = len(oks)
        out[prefix + "outcomes"] = "".join(map(str, oks))
        out[prefix + "scenes"] = scenes[prefix].hexdigest()
    return out
