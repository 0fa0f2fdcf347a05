"""The report's section on the world backbone: its card, its parts figure and the localisation chain."""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping
from pathlib import Path

from palmcast.report.chain import markdown as chain_markdown


def backbone_section(inputs: Mapping[str, Path], out_dir: Path) -> str:
    """The section text (empty when the run has no world backbone); copies parts.png into ``out_dir``."""
    if "pretrain" not in inputs:
        return ""
    d = Path(inputs["pretrain"])
    card = json.loads((d / "card.json").read_text(encoding="utf-8"))
    parts = []
    card_md = (d / "card.md").read_text(encoding="utf-8").split("\n", 2)[-1].strip()  # without its own title
    parts.append(card_md)
    if (d / "parts.png").is_file():
        shutil.copyfile(d / "parts.png", out_dir / "backbone_parts.png")
        parts.append("![predicted parts: four held-out renders, then four robot trial views](backbone_parts.png)")
    if "chain" in inputs and (Path(inputs["chain"]) / "chain.json").is_file():
        rec = json.loads((Path(inputs["chain"]) / "chain.json").read_text(encoding="utf-8"))
        parts += ["### The localisation chain, link by link", chain_markdown(rec, card["pretext"]).strip()]
    return "## The world backbone\n\n" + "\n\n".join(parts) + "\n"
