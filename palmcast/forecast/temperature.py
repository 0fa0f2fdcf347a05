"""The sampling spread: the CVAE prior's temperature τ (z ~ N(0, τ² I)), chosen on validation clips.

A per-timestep CVAE trained with β·KL samples too narrowly from N(0, I): its samples cover a
fraction of the real error. τ widens (or narrows) the prior at sampling time only; training is
unchanged. ``train.model.temperature: auto`` picks τ after training by this **rule**: sample
K trajectories for every validation clip at each τ of ``GRID`` (same seed), and take the τ with
the lowest mean **energy score**

    ES = E‖X − y‖ − ½ E‖X − X′‖        (X, X′ independent samples, y the labels)

where ‖·‖ is the mean over the clip's labelled steps of the palm's image distance (the ADE).
The energy score is a proper scoring rule: it is lowest in expectation when the samples follow
the true distribution, so it rewards neither a narrow sampler (best-of-K's blind spot is the
other way: it always prefers more spread) nor a wide one for its own sake. Ties go to the τ
nearer 1. The chosen τ is written into the checkpoint's config, so evaluate and the trials'
ModelPolicy (``model.sample``) sample with it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from palmcast.forecast import evaluate as ev

GRID: tuple[float, ...] = (0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0)


def energy_score(samples: np.ndarray, truth: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Per clip (N,): samples (N, K, T, 8), truth (N, T, 8), valid (N, T); NaN without a labelled step."""
    xy = np.asarray(samples, np.float64)[..., :2]
    ok = np.asarray(valid, bool) & np.all(np.isfinite(truth), axis=-1)  # (N, T)
    w = ok.astype(np.float64)
    n = w.sum(-1)  # (N,)
    t = np.where(ok[..., None], np.asarray(truth, np.float64)[..., :2], 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        to_truth = (np.linalg.norm(xy - t[:, None], axis=-1) * w[:, None]).sum(-1) / n[:, None]  # (N, K)
        pair = np.linalg.norm(xy[:, :, None] - xy[:, None, :], axis=-1)  # (N, K, K, T)
        between = (pair * w[:, None, None]).sum(-1) / n[:, None, None]  # (N, K, K)
        k = xy.shape[1]
        es = to_truth.mean(1) - 0.5 * between.sum((1, 2)) / max(k * (k - 1), 1)
    return np.where(n > 0, es, np.nan)


def sweep(model: Any, first: np.ndarray, goal: np.ndarray | None, truth: np.ndarray, valid: np.ndarray,
          k: int = 20, seed: int = 0, grid: tuple[float, ...] = GRID) -> dict[str, Any]:
    """Each τ's energy score, best-of-K and mean ADE, and spread on these clips, and the chosen τ."""
    rows = []
    for tau in grid:
        s = model.sample_batch(first, goal, k, seed, temperature=tau)
        m = ev.summarize(s, truth, valid)
        rows.append({"temperature": float(tau), "energy_score": float(np.nanmean(energy_score(s, truth, valid))),
                     "ade_best": m["ade_best"], "ade_mean": m["ade_mean"], "start_mean": m["start_mean"],
                     "spread": m["spread"]})
    best = min(rows, key=lambda r: (round(r["energy_score"], 6), abs(np.log(r["temperature"]))))
    return {"rule": "lowest mean energy score on validation clips", "num_samples": k, "seed": seed,
            "clips": int(len(first)), "chosen": best["temperature"], "sweep": rows}
