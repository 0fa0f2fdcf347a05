"""The README's results table quotes the committed sweeps: each learned method's mean and range.

Rebuilding a sweep without updating the README (or the reverse) fails here. The table has three
blocks: the main result (`sim`), then after a marker row the study before the world backbone
(`smoke` at commit 40f51ed), then after another the viewpoint ablation.
"""

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BEFORE = "*before the world backbone"
MARKER = "*ablation: human videos that never see the robot's viewpoints*"
# README row label -> the method whose rate it quotes
ROWS = {"unconditional": "uncond", "goal-conditioned": "goal"}
MAIN_ONLY = {"unconditional, 30% of the data": "uncond-30", "goal-conditioned, 30% of the data": "goal-30"}


def _table_rows() -> tuple[dict[str, str], dict[str, str], dict[str, str]]:
    """(main rows, the former study's rows, the ablation's rows): first cell -> the whole row."""
    main: dict[str, str] = {}
    former: dict[str, str] = {}
    ablation: dict[str, str] = {}
    target = None
    for line in (ROOT / "README.md").read_text().splitlines():
        if line.startswith("| method | Table 1"):
            target = main
        elif target is not None and not line.startswith("|"):
            break
        elif target is not None and line.startswith(f"| {BEFORE}"):
            target = former
        elif target is not None and line.startswith(f"| {MARKER}"):
            target = ablation
        elif target is not None:
            target.setdefault(line.split("|")[1].strip(), line)
    return main, former, ablation


def _quoted(sweep: str, method: str) -> str:
    """``mean/n (min–max`` as the README writes a method's rate over a sweep's points."""
    group = json.loads((ROOT / "reports" / sweep / "sweep.json").read_text())["groups"][0]
    m = group["metrics"][f"report: {method} (k/n)"]
    return f"{m['mean']:.1f}/{m['n']} ({m['min']}–{m['max']}"


@pytest.mark.parametrize(("sweep", "rows", "methods"), [
    ("sim-sweep", 0, {**ROWS, **MAIN_ONLY}),
    ("smoke-sweep", 1, {**ROWS, **MAIN_ONLY}),
    ("smoke-ego-locked-sweep", 2, ROWS),
])
def test_readme_quotes_each_sweep(sweep, rows, methods):
    table = _table_rows()[rows]
    for label, method in methods.items():
        assert label in table, f"README results: no row {label!r} for {sweep}"
        assert _quoted(sweep, method) in table[label], (label, _quoted(sweep, method), table[label])
