"""The report's figures read at a glance: one colour per method in every figure, legends
outside the data, visible zero bars, epochs on the loss x axis, door bins that show the claim."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.colors as mcolors
import pytest

from palmcast.report import ReportInputs, load_paper
from palmcast.report.figures import METHOD_COLORS, door_histogram_figure, loss_figure
from palmcast.report.render import report_figures
from palmcast.trials.design import METHODS
from palmcast.trials.results import read_csv

PAPER = Path(__file__).resolve().parents[2] / "data" / "paper_results.yaml"
LOSSES = {f"{v} {s}": ([0, 1, 2], [2.0, 1.5, 1.2] if s == "train" else [2.1, 1.8, 1.7])
          for v in ("uncond", "goal", "uncond-30", "goal-30") for s in ("train", "val")}


@pytest.fixture(scope="module")
def figs(trials_dirs):
    rows = [r for d in trials_dirs.values() for r in read_csv(d / "trials.csv")]
    # a cell with no success: its bar must still show
    rows = [dict(r, success="0", failure_mode=r["failure_mode"] or "stuck")
            if (r["method"], r["cell"]) == ("random", "door") else r for r in rows]
    inp = ReportInputs("smoke", rows, load_paper(PAPER), 20, losses=LOSSES,
                       calibration={"figures": {"a_px": 0.1}, "limits": {"a_px": 0.5}})
    out = report_figures(inp, list(METHODS))
    for f in out.values():
        f.canvas.draw()
    yield out
    import matplotlib.pyplot as plt

    for f in out.values():
        plt.close(f)


def _method_colours(fig):
    """(method, hex colour) of every artist tagged ``method:<name>`` (bars, lines, tick labels)."""
    from matplotlib.patches import Patch

    out = []
    for artist in fig.findobj(lambda a: str(a.get_gid() or "").startswith("method:")):
        c = artist.get_facecolor() if isinstance(artist, Patch) else artist.get_color()
        out.append((artist.get_gid().split(":", 1)[1], mcolors.to_hex(c)))
    return out


def test_every_method_has_the_same_colour_in_every_figure(figs):
    seen: dict[str, set[str]] = {}
    for name, fig in figs.items():
        for m, c in _method_colours(fig):
            seen.setdefault(m, set()).add(c)
            assert c == METHOD_COLORS[m], (name, m, c)
    assert set(METHODS) <= set(seen), sorted(seen)  # every method appears somewhere
    assert len(set(METHOD_COLORS.values())) == len(METHOD_COLORS)  # and no two share a colour


def test_legends_sit_outside_the_data(figs):
    for name, fig in figs.items():
        for ax in fig.axes:
            leg = ax.get_legend()
            if leg is None:
                continue
            lb, ab = leg.get_window_extent(), ax.get_window_extent()
            assert lb.x0 >= ab.x1 - 1, name


def test_zero_bars_are_visible(figs):
    fig = figs["success_table1.png"]
    ax = fig.axes[0]
    strokes = [ln for ln in ax.get_lines() if ln.get_gid() == "method:random" and list(ln.get_ydata()) == [0, 0]]
    assert strokes and strokes[0].get_linewidth() >= 2
    assert any(t.get_text() == "0" for t in ax.texts)


def test_loss_curves_train_solid_validation_dashed_over_epochs():
    fig = loss_figure(LOSSES)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "epoch"
    by_label = {ln.get_label(): ln for ln in ax.get_lines()}
    assert by_label["goal train"].get_linestyle() == "-" and by_label["goal validation"].get_linestyle() == "--"
    assert mcolors.to_hex(by_label["goal train"].get_color()) == METHOD_COLORS["goal"]
    assert len({mcolors.to_hex(ln.get_color()) for ln in ax.get_lines()}) == 4  # 4 variants, 4 colours


def test_loss_curves_circle_the_kept_epoch_on_the_validation_curve():
    ax = loss_figure(LOSSES, marks={"uncond": 1, "goal": 2}).axes[0]
    kept = {ln.get_gid(): (list(ln.get_xdata()), list(ln.get_ydata())) for ln in ax.get_lines()
            if (ln.get_gid() or "").startswith("kept:")}
    assert kept == {"kept:uncond": ([1], [1.8]), "kept:goal": ([2], [1.7])}


@pytest.mark.parametrize("threshold", [5.0, 7.5])
def test_door_bins_split_at_the_threshold_the_text_counts(threshold):
    openings = [0.0, 0.5, 3.0, 6.0, 12.0, 40.0, 88.0, 0.0, 1.0, -0.4]
    fig = door_histogram_figure(openings, threshold, "t")
    bars = list(fig.axes[0].patches)
    right = sum(p.get_height() for p in bars if p.get_x() >= threshold - 1e-9)
    left = sum(p.get_height() for p in bars if p.get_x() < threshold - 1e-9)
    assert right == sum(a > threshold for a in openings) and left + right == len(openings)
    assert all(math.isclose(p.get_width(), 5.0) for p in bars)
