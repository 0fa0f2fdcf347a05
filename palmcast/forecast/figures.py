"""Sampled palm trajectories drawn over a clip's first frame, beside the labelled one.

One picture per clip: the labelled path h_1..h_T (green, start as a filled dot),
the K prior samples (thin red), each at (x·W, y·H) of the frame. PNG via OpenCV,
so the bytes depend only on the pixels (no timestamps). The title goes on a band above the
frame (`palmcast.imaging.captions`).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from palmcast.imaging.captions import with_caption

__all__ = ["draw_forecast", "draw_spread_vs_error"]

LABEL = (60, 190, 60)  # BGR
SAMPLE = (50, 50, 220)


def _pixels(xy: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Normalised (…, 2) positions to int pixel coordinates, NaN-free and clipped far outside."""
    w, h = size
    px = np.nan_to_num(np.asarray(xy, np.float64) * [w, h], nan=-1.0).clip(-4 * max(w, h), 4 * max(w, h))
    return np.round(px).astype(np.int32)


def draw_forecast(frame_rgb: np.ndarray, samples: np.ndarray, truth: np.ndarray, valid: np.ndarray,
                  path: Path, title: str = "") -> None:
    """Write ``path``: ``frame_rgb`` (H, W, 3) uint8, ``samples`` (K, T, 8), ``truth`` (T, 8), ``valid`` (T,)."""
    img = cv2.cvtColor(np.ascontiguousarray(frame_rgb), cv2.COLOR_RGB2BGR)
    size = (img.shape[1], img.shape[0])
    for s in np.asarray(samples):
        cv2.polylines(img, [_pixels(s[:, :2], size).reshape(-1, 1, 2)], False, SAMPLE, 1, cv2.LINE_AA)
    keep = np.asarray(valid, bool)
    if keep.any():
        pts = _pixels(np.asarray(truth)[keep, :2], size)
        cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, LABEL, 2, cv2.LINE_AA)
        if keep[0]:
            cv2.circle(img, tuple(int(v) for v in pts[0]), 4, LABEL, -1, cv2.LINE_AA)
    if title:  # above the frame, on a dark band: legible on any frame, covers nothing
        img = with_caption(img, title)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"{path}: could not write the forecast figure")


def draw_spread_vs_error(record: dict, path: Path) -> None:
    """``path``: the temperature sweep (palmcast.forecast.temperature.sweep) as spread against error,
    one point per τ (energy score, best-of-K and mean ADE), the chosen τ ringed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = record["sweep"]
    spread = [r["spread"] for r in rows]
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    for key, label in (("energy_score", "energy score (the rule)"), ("ade_best", f"best-of-{record['num_samples']} ADE"),
                       ("ade_mean", "mean ADE")):
        ax.plot(spread, [r[key] for r in rows], marker="o", label=label)
        for r in rows:
            if r["temperature"] == record["chosen"]:
                ax.scatter([r["spread"]], [r[key]], s=140, facecolors="none", edgecolors="k")
    for r in rows:
        ax.annotate(f"τ {r['temperature']:g}", (r["spread"], r["ade_mean"]), fontsize=7,
                    textcoords="offset points", xytext=(2, 4))
    ax.set_xlabel("spread of the samples (normalised image units)")
    ax.set_ylabel("error on validation clips")
    ax.set_title(f"Sampling temperature: chosen τ = {record['chosen']:g} ({record['clips']} clips)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80, metadata={"Software": None})
    plt.close(fig)
