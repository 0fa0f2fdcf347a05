"""Do a study's frozen features locate the start cell better than a position prior? (palmcast.probes.start)

    .venv/bin/python scripts/start_probe.py [--profile smoke] [--row 1]

Reads the profile's latest features, labels and (smoke) synthesize truth under
artifacts/latest/<profile>/ and prints a Markdown table: validation cross-entropy
and top-1 accuracy of the labelled start cell for the position prior, and for a
linear probe on the training tokens (what the model sees) and on synthesize's
hand-free renders of the same first frames (what deployment sees).
``--row K`` probes for the cell of h_K instead of h_1 (the labels are in o_1's
coordinates): where the hand *will* be, e.g. at the contact, which o_1 shows as the
object rather than the hand.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from palmcast.features import encode_loaded, load_backbone
from palmcast.features.clip_tokens import clip_image
from palmcast.forecast.train import VAL_SPLITS, load_study
from palmcast.probes.start import fit_probe, start_cells


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--root", default=".", help="the project root (holds artifacts/)")
    ap.add_argument("--row", type=int, default=1, help="which pose to locate, 1-based (1: the start h_1)")
    args = ap.parse_args(argv)
    latest = Path(args.root) / "artifacts" / "latest" / args.profile
    features, labels = latest / "features" / "features", latest / "labels" / "labels"
    for p in (features, labels):
        if not p.is_dir():
            print(f"start_probe: {p}: missing; run `palmcast run --profile {args.profile} --until features` first",
                  file=sys.stderr)
            return 2
    record = json.loads((features / "backbone.json").read_text())
    if not record.get("grid"):
        print(f"start_probe: {features / 'backbone.json'}: no token grid; rerun the features stage", file=sys.stderr)
        return 2
    grid = tuple(record["grid"])
    study = load_study(features, labels)
    row = args.row - 1
    if not 0 <= row < study.traj.shape[1]:
        print(f"start_probe: --row {args.row}: the labels have rows 1..{study.traj.shape[1]}", file=sys.stderr)
        return 2
    tr, va = study.rows(("train",)), study.rows(VAL_SPLITS)
    tr, va = tr[study.valid[tr, row]], va[study.valid[va, row]]  # clips whose h_K was detected
    cells = start_cells(study.traj[:, row, :2], grid)
    n = grid[0] * grid[1]
    lines = [f"Cell of h_{args.row} on a {grid[0]}x{grid[1]} grid; {len(tr)} training, {len(va)} validation clips; "
             f"chance cross-entropy {math.log(n):.3f}.", "",
             "| predictor | weight decay | val CE | val top-1 | train CE |", "|---|---|---|---|---|",
             f"| position prior (ignores the image) | - | {fit_probe(None, cells[tr], None, cells[va], n).row()} |"]
    sets = {"training tokens": (study.first[tr], study.first[va])}
    truth = latest / "synthesize" / "truth"
    if truth.is_dir():
        from palmcast.forecast.evaluation import hand_free_frames

        free = hand_free_frames(truth, study.clips)
        if all(int(i) in free for i in np.concatenate([tr, va])):
            backbone = load_backbone(features / "backbone.json")
            both = [int(i) for i in np.concatenate([tr, va])]  # mirrored as the features stage mirrors clips
            enc = encode_loaded(backbone, lambda m: clip_image(free[both[m]], study.clips[both[m]].get("mirrored") == "1"),
                                len(both))
            sets["hand-free renders"] = (enc[: len(tr)], enc[len(tr):])
    for name, (xt, xv) in sets.items():
        for wd in (0.01, 0.1, 1.0):
            lines.append(f"| linear probe, {name} | {wd} | {fit_probe(xt, cells[tr], xv, cells[va], n, wd).row()} |")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
