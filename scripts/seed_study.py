"""How much do the results move with the training seed? (palmcast.probes.seed_study)

    .venv/bin/python scripts/seed_study.py [--seeds 0,1,2] [--variants uncond,goal] [--profile smoke] [-j 2]

Builds train → evaluate → trials of each learned variant once per training seed
(`palmcast run --set train.train.seed=S`, cached like any run; about 3 minutes per
seed on the smoke study with 2 cores) and prints a Markdown table: per seed each
variant's successes against the random baseline on the same trial seeds (exact
McNemar p, cells with separated intervals), then their mean and range and the
range of best-of-K and mean ADE. Run it from the project root.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from palmcast.probes.seed_study import VARIANTS, SeedStudyError, markdown, seed_study


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--profile", default=None, help="pipeline.yaml profile (default: its default_profile)")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--root", default=".", help="the project root (holds pipeline.yaml)")
    args = ap.parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        ap.error(f"--seeds {args.seeds!r}: give comma-separated integers")
    root = Path(args.root).resolve()
    if not (root / "pipeline.yaml").is_file():
        ap.error(f"{root}: no pipeline.yaml here (give --root)")
    try:
        results = seed_study(root, seeds, args.variants.split(","), args.profile, args.jobs)
    except SeedStudyError as exc:
        print(f"seed_study: {exc}", file=sys.stderr)
        return 1
    print(markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
