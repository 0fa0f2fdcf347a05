"""The start-cell probe: it finds a start that the tokens show, and not one they do not."""

import numpy as np

from palmcast.probes.start import fit_probe, start_cells


def _tokens(cells: np.ndarray, informative: bool, rng) -> np.ndarray:
    x = rng.normal(size=(len(cells), 6, 8)).astype(np.float32)
    if informative:
        x[np.arange(len(cells)), cells, 0] += 4.0  # the start cell's token lights up channel 0
    return x


def test_probe_beats_the_prior_only_when_tokens_show_the_start():
    rng = np.random.default_rng(0)
    cells = rng.integers(0, 6, 300)
    tr, va = slice(0, 200), slice(200, 300)
    prior = fit_probe(None, cells[tr], None, cells[va], 6)
    assert abs(prior.val_ce - np.log(6)) < 0.15  # uniform starts: the prior knows nothing
    x = _tokens(cells, True, rng)
    seen = fit_probe(x[tr], cells[tr], x[va], cells[va], 6, weight_decay=0.01)
    assert seen.val_ce < 0.5 * prior.val_ce and seen.val_accuracy > 0.9
    x = _tokens(cells, False, rng)
    blind = fit_probe(x[tr], cells[tr], x[va], cells[va], 6, weight_decay=0.1)
    assert blind.val_ce > prior.val_ce - 0.05 and blind.val_accuracy < 0.35


def test_start_cells_are_row_major_and_clamped():
    xy = np.array([[0.0, 0.0], [0.99, 0.0], [0.5, 0.99], [1.5, -0.2]])
    assert start_cells(xy, (2, 3)).tolist() == [0, 2, 4, 2]
