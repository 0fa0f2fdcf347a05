"""Every stage is glue over the library: at most 100 lines (a procedure belongs in palmcast/)."""

from __future__ import annotations

from pathlib import Path

STAGES = Path(__file__).resolve().parents[2] / "stages"


def test_every_stage_is_at_most_100_lines() -> None:
    lengths = {p.name: len(p.read_text(encoding="utf-8").splitlines()) for p in STAGES.glob("*.py")}
    assert len(lengths) >= 10, lengths  # the study's stages are there
    assert {n: k for n, k in lengths.items() if k > 100} == {}
