"""Can the deploy path execute a perfect forecast of a human clip? (palmcast.deploy_probe)

    .venv/bin/python scripts/deploy_probe.py [--trials-per-cell 6] [--seed 0]

Runs the oracle's script preceded by a human's approach (ready pose → pre-contact →
contact → motion) on seeded scenes of every Table 2 cell, under each deploy setting
(depth rule × when the gripper closes), and prints successes as a Markdown table.
Needs no pipeline outputs.
"""

from __future__ import annotations

import argparse

from palmcast.deploy_probe import probe


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials-per-cell", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.trials_per_cell < 1:
        ap.error("--trials-per-cell must be >= 1")
    print(probe(trials_per_cell=args.trials_per_cell, seed=args.seed).markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
