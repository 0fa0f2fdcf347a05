"""How much do the study's results move with the training seed? (``scripts/seed_study.py``)

A single training seed is one draw: on the smoke study two seeds of the same
setting differ by up to ±8 successes per 100 trials. This reruns the learned
variants' train → evaluate → trials chain once per seed (``--set
train.train.seed=S``; every seed's artifacts stay cached in the store, so a second
call is a lookup), and tabulates per seed what the report states for seed 0: each
variant's successes against the random baseline on the same trial seeds (exact
McNemar p, cells with separated intervals) and its best-of-K / mean ADE. At the end
the same stages are run once more without the override, so that
``artifacts/latest/<profile>`` points at the profile's own settings again.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from statistics import mean

from palmcast.report.tables import TABLE1, TABLE2, Row, paired_comparison
from palmcast.trials.results import read_csv

VARIANTS = ("uncond", "uncond-30", "goal", "goal-30")


class SeedStudyError(RuntimeError):
    """A pipeline run or one of its outputs that the seed study cannot use."""


@dataclass(frozen=True)
class SeedResult:
    """One variant under one training seed."""

    variant: str
    seed: int
    successes: int
    trials: int
    baseline_successes: int  # random, on the same trial seeds
    p_value: float
    cells_separated: int
    cells: int
    ade_best: float
    ade_mean: float


def variant_result(variant: str, seed: int, rows: Sequence[Row], metrics: dict) -> SeedResult:
    """The report's paired comparison (Table 1 for unconditional, Table 2 for goal variants) plus ADE."""
    cells = TABLE2 if variant.startswith("goal") else TABLE1
    c = paired_comparison(rows, variant, "random", cells)
    if not c.n_pairs:
        raise SeedStudyError(f"no paired trials of {variant} and random in the trials tables")
    model = metrics["methods"]["model"]["overall"]
    return SeedResult(variant, seed, c.method_successes, c.n_pairs, c.baseline_successes, c.p_value,
                      c.cells_separated, c.cells, float(model["ade_best"]), float(model["ade_mean"]))


def markdown(results: Sequence[SeedResult]) -> str:
    """Successes per seed (with p and separated cells) and their mean and range, one row per variant."""
    seeds = sorted({r.seed for r in results})
    variants = list(dict.fromkeys(r.variant for r in results))
    by = {(r.variant, r.seed): r for r in results}
    head = "| variant | " + " | ".join(f"seed {s}" for s in seeds) + " | mean | range | best-of-K ADE | mean ADE |"
    lines = [head, "|---" * (len(seeds) + 5) + "|"]
    for v in variants:
        rs = [by[(v, s)] for s in seeds if (v, s) in by]
        cells = []
        for s in seeds:
            r = by.get((v, s))
            cells.append("–" if r is None else f"{r.successes}/{r.trials} (random {r.baseline_successes}, "
                         f"p {r.p_value:.1g}, {r.cells_separated}/{r.cells} sep.)")
        k = [r.successes for r in rs]
        lines.append(
            f"| {v} | " + " | ".join(cells) + f" | {mean(k):.1f} | {min(k)}–{max(k)} | "
            f"{min(r.ade_best for r in rs):.3f}–{max(r.ade_best for r in rs):.3f} | "
            f"{min(r.ade_mean for r in rs):.3f}–{max(r.ade_mean for r in rs):.3f} |"
        )
    return "\n".join(lines)


Runner = Callable[[list[str]], str]  # palmcast CLI arguments -> its stdout


def cli_runner(project: Path) -> Runner:
    """Runs ``python -m palmcast.engine -C project ...``; a failure raises with the command's last words."""

    def run(args: list[str]) -> str:
        cmd = [sys.executable, "-m", "palmcast.engine", "-C", str(project), *args]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["(no output)"]
            raise SeedStudyError(f"palmcast {' '.join(args)}: exit {done.returncode}: {tail[0]}")
        return done.stdout

    return run


def seed_study(
    project: Path,
    seeds: Sequence[int],
    variants: Sequence[str] = VARIANTS,
    profile: str | None = None,
    jobs: int = 2,
    run: Runner | None = None,
) -> list[SeedResult]:
    """Build and read every (variant, seed); the random baseline's trials do not depend on the seed."""
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown or not variants:
        raise SeedStudyError(f"variants {list(variants)}: choose from {list(VARIANTS)}")
    if not seeds or len(set(seeds)) != len(seeds):
        raise SeedStudyError(f"seeds {list(seeds)}: give distinct training seeds")
    run = run or cli_runner(project)
    prof = ["--profile", profile] if profile else []
    targets = ["trials[random]", *(f"trials[{v}]" for v in variants), *(f"evaluate[{v}]" for v in variants)]
    results = []
    for seed in seeds:
        over = ["--set", f"train.train.seed={int(seed)}"]
        run(["run", "-q", "-j", str(jobs), *prof, *over, *targets])
        shown = json.loads(run(["show", "*", "--json", *prof, *over]))  # every stage's key and outputs at once
        random_rows = _rows(project, _output(shown, "trials[random]", "trials"))
        for v in variants:
            rows = [*random_rows, *_rows(project, _output(shown, f"trials[{v}]", "trials"))]
            metrics_dir = project / _output(shown, f"evaluate[{v}]", "metrics")
            metrics = json.loads((metrics_dir / "metrics.json").read_text())
            results.append(variant_result(v, int(seed), rows, metrics))
    # every run re-points artifacts/latest/<profile>; point it back at the profile's own settings
    # (a cache lookup when the seeds include the profile's own)
    run(["run", "-q", "-j", str(jobs), *prof, *targets])
    return results


def _output(shown: dict, stage: str, output: str) -> str:
    """Where ``palmcast show --json``'s record of ``stage`` says its ``output`` lives."""
    if not shown.get(stage, {}).get("built"):
        raise SeedStudyError(f"{stage} was not built by the run")
    return shown[stage]["outputs"][output]


def _rows(project: Path, trials_dir: str) -> list[Row]:
    return read_csv(project / trials_dir / "trials.csv")
