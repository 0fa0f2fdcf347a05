"""The report's figures: matplotlib (Agg), byte-stable PNGs that read at a glance.

Conventions every figure keeps: one colour per method (`METHOD_COLORS`, the same
in every figure; a variant of the model takes its method's colour), legends
outside the data, a bar of height 0 still visible (a short stroke at 0 and a
"0"), figures in the same unit as the table beside them. Every artist drawn
for a method carries ``gid="method:<name>"`` so a test can check the colours.

`save_png` strips the software stamp from the PNG metadata (matplotlib writes
no timestamp into PNGs), fixes the DPI and the font, and closes the figure, so
the same data always give the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from palmcast.report.tables import COLUMN_LABELS, METHOD_LABELS, Row, count_cell, failure_counts  # noqa: E402
from palmcast.trials.design import FAILURE_MODES, METHODS, Cell  # noqa: E402

DPI = 100
# One colour per method in every figure: the model's variants in blues/greens (lighter for
# less data), the baselines in colours none of them uses; black is kept for the paper's ◆.
METHOD_COLORS: dict[str, str] = {
    "uncond": "#1f5fa8",
    "uncond-30": "#8ab8e6",
    "goal": "#1e8449",
    "goal-30": "#8fd19e",
    "uncond-refined": "#134074",  # the grasp-refinement ablations: their variant's colour, darker
    "goal-refined": "#0b5345",
    "blind": "#a9a9a9",  # the blind ablation: a grey beside random's
    "scene_flow": "#d35400",
    "random": "#7f8c8d",
    "oracle": "#7d3c98",
}
FAILURE_COLORS: dict[str, str] = {"no_contact": "#c0392b", "stuck": "#f0b27a", "wrong_goal": "#f7dc6f"}
SPARE_COLORS = ("#34495e", "#b7950b", "#a93226", "#148f77")
STYLE = {"font.family": "DejaVu Sans", "font.size": 9, "svg.hashsalt": "palmcast", "path.simplify": False}
assert set(METHOD_COLORS) == set(METHODS), "every method needs its colour"


def method_color(name: str) -> str:
    """The colour of a method, or of a model variant named like one (``uncond``, ``goal-30``);
    another name gets a spare colour picked from its letters (stable across runs)."""
    if name in METHOD_COLORS:
        return METHOD_COLORS[name]
    return SPARE_COLORS[sum(map(ord, name)) % len(SPARE_COLORS)]


def save_png(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a deterministic PNG at ``path`` and close it."""
    fig.savefig(path, format="png", dpi=DPI, metadata={"Software": None}, bbox_inches="tight", pad_inches=0.08)
    plt.close(fig)
    return Path(path)


def _legend_outside(ax: Axes, **kw: Any) -> None:
    """The legend right of the axes, so it never covers a bar or a line."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False, fontsize=7, **kw)


def _zero_marks(ax: Axes, xs: Sequence[float], width: float, color: str, gid: str) -> None:
    """A stroke at 0 and a "0" above it for bars whose value is 0 (with trials behind them)."""
    for x in xs:
        ax.plot([x - width / 2, x + width / 2], [0, 0], color=color, linewidth=3, solid_capstyle="butt",
                clip_on=False, zorder=4, gid=gid)
        ax.text(x, 1.5, "0", ha="center", va="bottom", fontsize=6, color="#333333")


def success_figure(
    rows: Sequence[Row],
    cells: Sequence[Cell],
    methods: Sequence[str],
    paper: Mapping[str, Mapping[str, Any]],
    title: str,
) -> Figure:
    """Grouped bars: success rate per cell and method, Wilson 95% error bars, paper figures as ◆."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(9, 3.6))
        width = 0.8 / max(1, len(methods))
        x = np.arange(len(cells))
        paper_shown = False
        for j, m in enumerate(methods):
            ivs = [count_cell(rows, m, c) for c in cells]
            rate = np.array([iv.rate for iv in ivs]) * 100
            err = np.array([[iv.rate - iv.low for iv in ivs], [iv.high - iv.rate for iv in ivs]]) * 100
            pos = x - 0.4 + width * (j + 0.5)
            gid = f"method:{m}"
            ax.bar(pos, rate, width, yerr=err, capsize=2, color=method_color(m), gid=gid,
                   error_kw={"ecolor": "#444444", "elinewidth": 0.8},
                   label=METHOD_LABELS[m].split(" (")[0] + f" [{m}]")
            _zero_marks(ax, [p for p, iv in zip(pos, ivs, strict=True) if iv.n and iv.k == 0], width, method_color(m), gid)
            ref = paper.get(m, {})
            ys = [ref.get(c.name) for c in cells]
            pts = [(p, y) for p, y in zip(pos, ys, strict=True) if y is not None]
            if pts:
                ax.scatter([p for p, _ in pts], [y for _, y in pts], marker="D", s=14, color="black", zorder=5,
                           label=None if paper_shown else "paper's figure")
                paper_shown = True
        ax.set_xticks(x, [COLUMN_LABELS[c.name] for c in cells])
        ax.set_ylim(0, 105)
        ax.set_ylabel("success rate (% of trials)")
        ax.set_title(title + ": success per cell (bars: Wilson 95% interval; ◆ paper)")
        _legend_outside(ax)
    return fig


def door_histogram_figure(openings_deg: Sequence[float], threshold_deg: float, title: str) -> Figure:
    """Histogram of how far each trial opened a closed door (degrees), in 5° bins, with the
    threshold the text counts against marked, so the bars show the claim the text makes."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(5.5, 3.2))
        a = np.asarray(openings_deg, dtype=float)
        step = 5.0  # bins aligned on the threshold, so the bars right of the line are the text's count
        low = min(0.0, float(a.min())) if a.size else 0.0
        high = max(90.0, float(a.max())) if a.size else 90.0
        lo = threshold_deg - step * math.ceil((threshold_deg - low) / step + 1e-9)
        hi = threshold_deg + step * max(1, math.ceil((high - threshold_deg) / step - 1e-9))
        edges = np.arange(lo, hi + step / 2, step)
        counts, edges = np.histogram(a, bins=edges)
        above = int(np.sum(a > threshold_deg))
        ax.bar(edges[:-1], counts, width=np.diff(edges), align="edge", color=method_color("uncond"),
               edgecolor="white", gid="method:uncond", label=f"trials ({len(a)})")
        ax.axvline(threshold_deg, color="#c0392b", linestyle="--", linewidth=1,
                   label=f"opened: > {threshold_deg:g}° ({above} of {len(a)})")
        ax.set_xlim(lo, hi)
        ax.set_xlabel("door opened during the trial (°, final − initial angle; 5° bins)")
        ax.set_ylabel("trials")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(title)
        _legend_outside(ax)
    return fig


def failure_figure(rows: Sequence[Row], methods: Sequence[str]) -> Figure:
    """Stacked bars: each method's failures split by mode, as a share of its failures (the
    unit of the failure table); the bar label says how many failures that is."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7, 3.2))
        counts = {m: failure_counts(rows, m) for m in methods}
        totals = np.array([sum(counts[m].values()) for m in methods], dtype=float)
        bottom = np.zeros(len(methods))
        x = np.arange(len(methods))
        for mode in FAILURE_MODES:
            vals = np.array([counts[m][mode] for m in methods], dtype=float) / np.maximum(totals, 1) * 100
            ax.bar(x, vals, 0.7, bottom=bottom, color=FAILURE_COLORS.get(mode, SPARE_COLORS[0]), edgecolor="white",
                   label=mode.replace("_", " "))
            bottom += vals
        for i, t in enumerate(totals):
            if t == 0:
                ax.text(x[i], 2, "no failures", ha="center", va="bottom", fontsize=7, rotation=90)
        ax.set_xticks(x, [f"{m}\n({int(t)} failures)" for m, t in zip(methods, totals, strict=True)], fontsize=7)
        for tick, m in zip(ax.get_xticklabels(), methods, strict=True):
            tick.set_color(method_color(m))
            tick.set_gid(f"method:{m}")
        ax.set_ylabel("% of the method's failures")
        ax.set_ylim(0, 100)
        ax.set_title("Failure modes (share of each method's failures, as in the table)")
        _legend_outside(ax)
    return fig


def loss_figure(curves: Mapping[str, tuple[Sequence[float], Sequence[float]]], ylabel: str = "loss",
                marks: Mapping[str, float] | None = None) -> Figure:
    """Training curves per variant over epochs: train solid, validation dashed, one colour per
    variant (its method's). ``curves`` keys are ``"<variant> train"`` / ``"<variant> val"``;
    ``marks``: variant -> the epoch whose weights were kept, circled on its validation curve."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.5, 3.4))
        for name, (epochs, vals) in sorted(curves.items()):
            variant, _, split = name.rpartition(" ")
            variant = variant or name
            val = split.startswith("val")
            ax.plot(epochs, vals, color=method_color(variant), linestyle="--" if val else "-",
                    marker="o" if len(epochs) <= 12 else None, markersize=2.5, linewidth=1.3,
                    label=f"{variant} {'validation' if val else 'train'}", gid=f"method:{variant}")
            if val and marks and variant in marks and marks[variant] in epochs:
                i = list(epochs).index(marks[variant])
                ax.plot([epochs[i]], [vals[i]], "o", markersize=6, markerfacecolor="none",
                        color=method_color(variant), gid=f"kept:{variant}")
        ax.set_xlabel("epoch")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(ylabel)
        ax.set_title("Training loss (solid: train, dashed: validation)")
        if curves:
            _legend_outside(ax)
    return fig


def bars_figure(
    values: Mapping[str, float], title: str, xlabel: str, limits: Mapping[str, float] | None = None
) -> Figure:
    """One horizontal bar per named scalar (names readable), with its limit as a red tick when given."""
    with plt.rc_context(STYLE):
        names = sorted(values)
        fig, ax = plt.subplots(figsize=(6, 0.6 + 0.22 * len(names)))
        y = np.arange(len(names))
        ax.barh(y, [values[n] for n in names], color="#5d6d7e", height=0.6)
        for i, n in enumerate(names):
            if limits and n in limits:
                ax.plot([limits[n]] * 2, [i - 0.4, i + 0.4], color="#c0392b", linewidth=2)
        ax.set_yticks(y, [n.replace("_", " ") for n in names], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel(xlabel)
        ax.set_title(title)
    return fig
