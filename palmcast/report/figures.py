"""The report's figures: matplotlib (Agg), byte-stable PNGs.

`save_png` strips the software stamp from the PNG metadata (matplotlib writes
no timestamp into PNGs), fixes the DPI and the font, and closes the figure, so
the same data always give the same bytes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from palmcast.report.tables import COLUMN_LABELS, METHOD_LABELS, Row, count_cell, failure_counts  # noqa: E402
from palmcast.trials.design import FAILURE_MODES, Cell  # noqa: E402

DPI = 100
COLORS = ("#1b6ca8", "#7fb3d5", "#d35400", "#7f8c8d", "#27ae60", "#8e44ad", "#c0392b")
STYLE = {"font.family": "DejaVu Sans", "font.size": 9, "svg.hashsalt": "palmcast", "path.simplify": False}


def save_png(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a deterministic PNG at ``path`` and close it."""
    fig.savefig(path, format="png", dpi=DPI, metadata={"Software": None})
    plt.close(fig)
    return Path(path)


def success_figure(
    rows: Sequence[Row],
    cells: Sequence[Cell],
    methods: Sequence[str],
    paper: Mapping[str, Mapping[str, Any]],
    title: str,
) -> Figure:
    """Grouped bars: success rate per cell and method, Wilson 95% error bars, paper figures as ◆."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(8, 3.6))
        width = 0.8 / max(1, len(methods))
        x = np.arange(len(cells))
        for j, m in enumerate(methods):
            ivs = [count_cell(rows, m, c) for c in cells]
            rate = np.array([iv.rate for iv in ivs]) * 100
            err = np.array([[iv.rate - iv.low for iv in ivs], [iv.high - iv.rate for iv in ivs]]) * 100
            pos = x - 0.4 + width * (j + 0.5)
            ax.bar(pos, rate, width, yerr=err, capsize=2, color=COLORS[j % len(COLORS)], label=METHOD_LABELS[m].split(" (")[0] + f" [{m}]")
            ref = paper.get(m, {})
            ys = [ref.get(c.name) for c in cells]
            pts = [(p, y) for p, y in zip(pos, ys, strict=True) if y is not None]
            if pts:
                ax.scatter([p for p, _ in pts], [y for _, y in pts], marker="D", s=14, color="black", zorder=3)
        ax.set_xticks(x, [COLUMN_LABELS[c.name] for c in cells])
        ax.set_ylim(0, 105)
        ax.set_ylabel("success rate (%)")
        ax.set_title(title + "  (◆ paper)")
        ax.legend(fontsize=7, ncols=2, loc="upper left")
        fig.tight_layout()
    return fig


def door_histogram_figure(angles_deg: Sequence[float], bins: Sequence[float], title: str) -> Figure:
    """Histogram of final door opening angles (degrees) over trials from a closed door."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(4.5, 3.2))
        counts, edges = np.histogram(np.asarray(angles_deg, dtype=float), bins=np.asarray(bins, dtype=float))
        ax.bar(edges[:-1], counts, width=np.diff(edges), align="edge", color=COLORS[0], edgecolor="white")
        ax.set_xlabel("final door opening angle (°)")
        ax.set_ylabel(f"trials (of {len(angles_deg)})")
        ax.set_title(title)
        fig.tight_layout()
    return fig


def failure_figure(rows: Sequence[Row], methods: Sequence[str]) -> Figure:
    """Stacked bars: each method's failures split by mode (share of its trials)."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6, 3.2))
        bottom = np.zeros(len(methods))
        totals = np.array([max(1, sum(r["method"] == m for r in rows)) for m in methods], dtype=float)
        for j, mode in enumerate(FAILURE_MODES):
            vals = np.array([failure_counts(rows, m)[mode] for m in methods], dtype=float) / totals * 100
            ax.bar(methods, vals, bottom=bottom, color=COLORS[j + 2], label=mode.replace("_", " "))
            bottom += vals
        ax.set_ylabel("% of trials")
        ax.set_ylim(0, 100)
        ax.set_title("Failure modes")
        ax.legend(fontsize=7)
        fig.tight_layout()
    return fig


def loss_figure(curves: Mapping[str, tuple[Sequence[float], Sequence[float]]], ylabel: str = "loss") -> Figure:
    """Training curves: one line per variant, (steps, values)."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(5.5, 3.2))
        for j, (name, (steps, vals)) in enumerate(sorted(curves.items())):
            ax.plot(steps, vals, color=COLORS[j % len(COLORS)], label=name, linewidth=1)
        ax.set_xlabel("step")
        ax.set_ylabel(ylabel)
        ax.set_title("Training loss")
        if curves:
            ax.legend(fontsize=7)
        fig.tight_layout()
    return fig


def bars_figure(
    values: Mapping[str, float], title: str, ylabel: str, limits: Mapping[str, float] | None = None
) -> Figure:
    """One bar per named scalar (label quality, calibration figures), with its limit as a tick when given."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(5.5, 3.0))
        names = sorted(values)
        ax.bar(range(len(names)), [values[n] for n in names], color=COLORS[0])
        for i, n in enumerate(names):
            if limits and n in limits:
                ax.plot([i - 0.4, i + 0.4], [limits[n]] * 2, color=COLORS[2], linewidth=2)
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize=7)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        fig.tight_layout()
    return fig
