"""Figures the README quotes, recomputed from where they come from (issue 35): the committed reports
(results.json, the sweeps' sweep.json) and docs/benchmarks.md. Editing one side without the other
fails here, as tests/layout/test_readme_results.py does for the results table's rates."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def readme() -> str:
    return " ".join((ROOT / "README.md").read_text().split())  # wrapped lines joined


def two_significant(p: float) -> str:
    """The README's p-value format: two significant figures, trailing zeros kept (0.090, 1.0e-05)."""
    return f"{p:#.2g}"


def _sweep_p(sweep: str, method: str, against: str = "random") -> list[float]:
    group = json.loads((ROOT / "reports" / sweep / "sweep.json").read_text())["groups"][0]
    return group["metrics"][f"report: {method}.p_vs_{against}"]["values"]


MARKERS = ("| *before the world backbone", "| *ablation")  # the results table's blocks: sim, smoke before, ablation


def _table_row(label: str, block: int) -> str:
    rows = [ln for ln in (ROOT / "README.md").read_text().splitlines() if ln.startswith("| ")]
    cuts = [0] + [next(i for i, ln in enumerate(rows) if ln.startswith(m)) for m in MARKERS] + [len(rows)]
    return next(ln for ln in rows[cuts[block]:cuts[block + 1]] if ln.split("|")[1].strip() == label)


@pytest.mark.parametrize(("label", "sweep", "method", "block"), [
    ("unconditional", "sim-sweep", "uncond", 0),
    ("unconditional, 30% of the data", "sim-sweep", "uncond-30", 0),
    ("goal-conditioned", "sim-sweep", "goal", 0),
    ("goal-conditioned, 30% of the data", "sim-sweep", "goal-30", 0),
    ("the unconditional model trained without images (blind ablation)", "sim-sweep", "blind", 0),
    ("unconditional", "smoke-sweep", "uncond", 1),
    ("unconditional, 30% of the data", "smoke-sweep", "uncond-30", 1),
    ("goal-conditioned", "smoke-sweep", "goal", 1),
    ("goal-conditioned, 30% of the data", "smoke-sweep", "goal-30", 1),
    ("the unconditional model trained without images (blind ablation)", "smoke-sweep", "blind", 1),
    ("unconditional", "smoke-ego-locked-sweep", "uncond", 2),
    ("goal-conditioned", "smoke-ego-locked-sweep", "goal", 2),
    ("the model trained without images", "smoke-ego-locked-sweep", "blind", 2),
])
def test_results_table_p_values_are_the_sweeps_to_two_significant_figures(label, sweep, method, block):
    cell = _table_row(label, block).split("|")[4].strip()
    assert cell.startswith(", ".join(two_significant(p) for p in _sweep_p(sweep, method))), (label, cell)


def test_blind_comparisons_quoted_in_the_text_are_the_sweeps():
    text = readme()
    ps = ", ".join(two_significant(p) for p in _sweep_p("sim-sweep", "uncond", "blind"))
    assert f"`uncond` against `blind`, one-sided p = {ps}" in text, ps


def test_contact_error_ranges_are_the_committed_reports():
    forecast = json.loads((ROOT / "reports/sim/results.json").read_text())["forecast"]
    model = [v["robot_contact_error"] for v in forecast.values()]
    constant = [v["robot_contact_error_constant"] for v in forecast.values()]
    quoted = (f"the models put the contact {min(model):.2f}–{max(model):.2f} from the oracle's on the trials' own "
              f"images, where a constant gets {min(constant):.2f}–{max(constant):.2f}")
    assert quoted in readme(), quoted


def test_the_front_door_saving_is_the_benchmarks_table():
    page = (ROOT / "docs/benchmarks.md").read_text()
    section = page[page.index("**The front door (2026-12-25"):]
    rows = {ln.split("|")[1].strip(): ln.split("|")[2:-2] for ln in section.splitlines()[:20] if ln.startswith("| ")}
    runs = len(rows["no-op `run`, 7-stage pipeline"])
    def number(cell: str) -> float:
        return float(re.search(r"[\d.]+", cell)[0])

    saved = []
    for i in range(runs):
        whole = [float(x) for x in re.findall(r"[\d.]+", rows["the same two through the whole engine"][i])]
        door = [number(rows["no-op `run`, 7-stage pipeline"][i]), number(rows["`status`, 7-stage pipeline"][i])]
        saved += [w - d for w, d in zip(whole, door, strict=True)]
    quoted = f"saved {min(saved):.0f}–{max(saved):.0f} ms a command in the {['', 'one', 'two', 'three', 'four', 'five', 'six', 'seven'][runs]} idle runs tabulated there"
    assert quoted in readme(), (quoted, saved)


def test_the_training_estimate_is_the_benchmarks_page():
    page = (ROOT / "docs/benchmarks.md").read_text()
    row = next(ln for ln in page.splitlines() if ln.startswith("| train, 4 variants, 100 epochs"))
    minutes = re.search(r"about (\d+) min per 10,000 training clips", row)[1]
    assert f"about {minutes} min of training per 10,000 clips for the four main variants together" in readme()
