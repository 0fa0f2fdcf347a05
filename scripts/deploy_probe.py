"""Can the deploy path execute a perfect forecast of a human clip? (palmcast.probes.deploy)

    .venv/bin/python scripts/deploy_probe.py [--trials-per-cell 6] [--seed 0]
    .venv/bin/python scripts/deploy_probe.py --start-offsets 0,0.01,0.02,0.04,0.08

Runs the oracle's script preceded by a human's approach (ready pose → pre-contact →
contact → motion) on seeded scenes of every Table 2 cell, under each deploy setting
(depth rule × when the gripper closes), and prints successes as a Markdown table.
With ``--start-offsets`` it instead shifts that perfect forecast's pixels by each
distance (normalised x/W, y/H, the unit of evaluate's start error) and deploys it
with the smoke setting (surface rule, grasp on reach): how precise must a forecast
be? Needs no pipeline outputs.
"""

from __future__ import annotations

import argparse

from palmcast.probes.deploy import probe, start_tolerance


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials-per-cell", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start-offsets", help="comma-separated shifts of the forecast's pixels, e.g. 0,0.02,0.05")
    args = ap.parse_args(argv)
    if args.trials_per_cell < 1:
        ap.error("--trials-per-cell must be >= 1")
    if args.start_offsets is None:
        print(probe(trials_per_cell=args.trials_per_cell, seed=args.seed).markdown())
        return 0
    try:
        offsets = [float(v) for v in args.start_offsets.split(",")]
        result = start_tolerance(offsets, trials_per_cell=args.trials_per_cell, seed=args.seed)
    except ValueError as exc:
        ap.error(f"--start-offsets {args.start_offsets!r}: {exc}")
    print(result.markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
