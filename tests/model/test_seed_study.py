"""The seed study's table: one row per variant, a column per seed, mean and range (palmcast.probes.seed_study)."""

import pytest

from palmcast.probes.seed_study import SeedResult, SeedStudyError, markdown, seed_study


def _r(variant: str, seed: int, k: int, best: float) -> SeedResult:
    return SeedResult(variant, seed, k, 100, 6, 1e-5, 2, 5, best, best + 0.03)


def test_markdown_has_a_column_per_seed_and_the_mean_and_range():
    md = markdown([_r("uncond", 0, 44, 0.075), _r("uncond", 1, 41, 0.078), _r("goal", 0, 40, 0.076),
                   _r("uncond", 2, 34, 0.081)])
    lines = md.splitlines()
    assert lines[0] == "| variant | seed 0 | seed 1 | seed 2 | mean | range | best-of-K ADE | mean ADE |"
    assert lines[2].startswith("| uncond | 44/100 (random 6, p 1e-05, 2/5 sep.) | 41/100")
    assert lines[2].endswith("| 39.7 | 34–44 | 0.075–0.081 | 0.105–0.111 |")
    assert lines[3].startswith("| goal | 40/100 (random 6, p 1e-05, 2/5 sep.) | – | – | 40.0 | 40–40 |")


def test_bad_variants_and_seeds_are_refused_before_anything_runs(tmp_path):
    def never(args):
        raise AssertionError(f"ran {args}")

    with pytest.raises(SeedStudyError, match="choose from"):
        seed_study(tmp_path, [0], ["uncond", "bogus"], run=never)
    with pytest.raises(SeedStudyError, match="distinct"):
        seed_study(tmp_path, [1, 1], run=never)
