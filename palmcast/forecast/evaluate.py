"""Forecasting metrics for sampled palm trajectories, and the baselines they are judged against.

Every method gives K samples per validation clip, (N, K, T, 8) absolute poses, so
best-of-K compares like with like. With p = (x, y) the palm centre in normalised
image coordinates (x/W, y/H) and valid steps V of a clip:

- ADE_k = mean_{t∈V} ||p̂_{k,t} − p_t||,  FDE_k = ||p̂_{k,t*} − p_{t*}|| (t* the last valid step)
- start_k = ||p̂_{k,1} − p_1|| (clips whose h_1 is labelled)
- orientation_k = mean_{t∈V} ∠(R̂_{k,t}, R_t) in degrees (geodesic angle)
- best-of-K: min over k (orientation: of the best-ADE sample); mean: average over k
- spread: mean_t sqrt(mean_k ||p̂_{k,t} − p̄_t||²), how diverse the samples are.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from palmcast.errors import PalmcastError
from palmcast.forecast.train import prepare_targets
from palmcast.geometry.so3 import exp_so3

METRICS = ("ade_best", "ade_mean", "fde_best", "fde_mean", "start_best", "start_mean",
           "rot_best_deg", "rot_mean_deg", "spread")


class EvaluationError(PalmcastError, ValueError):
    """Inputs the evaluation cannot score; the message says what shapes are valid."""


def _rotation_angle_deg(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Geodesic angle between rotation matrices (..., 3, 3) in degrees."""
    cos = (np.einsum("...ij,...ij->...", r_a, r_b) - 1.0) / 2.0  # trace(R_aᵀ R_b) = Σ R_a ∘ R_b
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def sample_errors(samples: np.ndarray, truth: np.ndarray, valid: np.ndarray) -> dict[str, np.ndarray]:
    """Per clip and sample errors: samples (N, K, T, 8), truth (N, T, 8), valid (N, T).

    Returns ade, fde, rot (N, K) and start (N, K) (NaN where h_1 is unlabelled);
    rows of clips without any valid step are NaN.
    """
    samples = np.asarray(samples, np.float64)
    truth = np.asarray(truth, np.float64)
    valid = np.asarray(valid, bool) & np.all(np.isfinite(truth), axis=-1)
    if samples.ndim != 4 or samples.shape[0] != truth.shape[0] or samples.shape[2:] != truth.shape[1:]:
        raise EvaluationError(f"samples must be (N, K, T, 8) matching truth (N, T, 8); got {samples.shape}, {truth.shape}")
    t_safe = np.where(valid[..., None], truth, 0.0)
    w = valid.astype(np.float64)[:, None, :]  # (N, 1, T)
    n_valid = w.sum(-1)  # (N, 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        dist = np.linalg.norm(samples[..., :2] - t_safe[:, None, :, :2], axis=-1)  # (N, K, T)
        ade = (dist * w).sum(-1) / n_valid  # (N, K)
        last = np.where(valid.any(1), valid.shape[1] - 1 - np.argmax(valid[:, ::-1], axis=1), 0)  # (N,)
        fde = np.take_along_axis(dist, last[:, None, None], axis=2)[..., 0]  # (N, K)
        fde = np.where(valid.any(1)[:, None], fde, np.nan)
        start = np.where(valid[:, :1], dist[..., 0], np.nan)  # (N, K)
        ang = _rotation_angle_deg(exp_so3(samples[..., 5:8]), exp_so3(t_safe[:, None, :, 5:8]))  # (N, K, T)
        rot = (ang * w).sum(-1) / n_valid
    return {"ade": ade, "fde": fde, "start": start, "rot": rot}


def spread(samples: np.ndarray) -> np.ndarray:
    """Per clip: mean over t of the RMS distance of the K sampled palm positions to their mean. (N,)"""
    xy = np.asarray(samples, np.float64)[..., :2]  # (N, K, T, 2)
    dev = xy - xy.mean(1, keepdims=True)
    return np.sqrt((dev**2).sum(-1).mean(1)).mean(-1)


def summarize(samples: np.ndarray, truth: np.ndarray, valid: np.ndarray) -> dict[str, float]:
    """The METRICS averaged over clips (each metric over the clips where it is defined)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: clips where a metric is undefined
        return _summarize(samples, truth, valid)


def _summarize(samples: np.ndarray, truth: np.ndarray, valid: np.ndarray) -> dict[str, float]:
    e = sample_errors(samples, truth, valid)
    best = np.nanargmin(np.where(np.isnan(e["ade"]), np.inf, e["ade"]), axis=1)  # (N,)
    rows = np.arange(len(best))
    out = {
        "ade_best": np.nanmin(e["ade"], 1), "ade_mean": np.nanmean(e["ade"], 1),
        "fde_best": np.nanmin(e["fde"], 1), "fde_mean": np.nanmean(e["fde"], 1),
        "start_best": np.nanmin(e["start"], 1), "start_mean": np.nanmean(e["start"], 1),
        "rot_best_deg": e["rot"][rows, best], "rot_mean_deg": np.nanmean(e["rot"], 1),
        "spread": spread(samples),
    } if np.isfinite(e["ade"]).any() else {}
    if not out:
        raise EvaluationError("no validation clip has a valid label to score")
    has = ~np.isnan(e["ade"][:, 0])
    res = {k: float(np.nanmean(v[has])) if np.isfinite(v[has]).any() else float("nan") for k, v in out.items()}
    res["clips"] = int(has.sum())
    return res


# ------------------------------------------------------------------------------- baselines


def _filled(traj: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Training trajectories with missing steps filled (see train.prepare_targets)."""
    from palmcast.geometry.deltas import from_deltas

    h1, deltas, _ = prepare_targets(traj, valid)
    return from_deltas(h1, deltas)


def zero_motion(train_traj: np.ndarray, train_valid: np.ndarray, n: int, k: int, seed: int) -> np.ndarray:
    """K start poses drawn from the training clips' labelled h_1, each held still: (n, K, T, 8)."""
    starts = np.asarray(train_traj, np.float64)[np.asarray(train_valid, bool)[:, 0], 0]  # (M, 8)
    if len(starts) == 0:
        raise EvaluationError("zero-motion baseline: no training clip has a labelled h_1")
    pick = np.random.default_rng(seed).integers(0, len(starts), size=(n, k))
    T = train_traj.shape[1]
    return np.repeat(starts[pick][:, :, None, :], T, axis=2)


def random_trajectories(train_traj: np.ndarray, train_valid: np.ndarray, n: int, k: int, seed: int) -> np.ndarray:
    """K random training trajectories per clip: (n, K, T, 8)."""
    full = _filled(train_traj, train_valid)
    pick = np.random.default_rng(seed).integers(0, len(full), size=(n, k))
    return full[pick]


def descriptor(first: np.ndarray, goal: np.ndarray | None = None) -> np.ndarray:
    """Feature-space descriptor of a clip: flattened tokens (spatial layout kept), L2-normalised. (N, D)"""
    d = np.asarray(first, np.float32).reshape(len(first), -1)
    if goal is not None:
        d = np.concatenate([d, np.asarray(goal, np.float32).reshape(len(goal), -1)], 1)
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-8)


def nearest_neighbours(
    train_desc: np.ndarray, train_traj: np.ndarray, train_valid: np.ndarray, query_desc: np.ndarray, k: int
) -> np.ndarray:
    """The trajectories of the K training clips nearest in feature space (cosine): (n, K, T, 8)."""
    full = _filled(train_traj, train_valid)
    sim = query_desc @ train_desc.T  # (n, M)
    k_eff = min(k, len(full))
    idx = np.argsort(-sim, axis=1, kind="stable")[:, :k_eff]  # (n, K)
    if k_eff < k:
        idx = np.concatenate([idx, np.repeat(idx[:, :1], k - k_eff, 1)], 1)
    return full[idx]


def noise_like(reference: np.ndarray, train_traj: np.ndarray, train_valid: np.ndarray, seed: int) -> np.ndarray:
    """A decoder that outputs noise with the spread of ``reference`` samples (N, K, T, 8).

    Samples are the mean training trajectory plus Gaussian noise whose per-(t, dim)
    standard deviation is the reference's across-sample std averaged over clips.
    It ignores the image, so a sound evaluation must rank it below the baselines' skill.
    """
    ref = np.asarray(reference, np.float64)
    std = ref.std(1).mean(0)  # (T, 8)
    mean = _filled(train_traj, train_valid).mean(0)  # (T, 8)
    eps = np.random.default_rng(seed).standard_normal(ref.shape)
    return mean + eps * std


# ------------------------------------------------------------------------------- the table


def per_task(samples: np.ndarray, truth: np.ndarray, valid: np.ndarray, tasks: Sequence[str]) -> dict[str, dict[str, float]]:
    """summarize() restricted to each task's clips."""
    tasks_arr = np.asarray(list(tasks))
    out = {}
    for t in sorted(set(tasks_arr.tolist())):
        sel = tasks_arr == t
        try:
            out[t] = summarize(samples[sel], truth[sel], valid[sel])
        except EvaluationError:
            continue
    return out


def compare(
    methods: dict[str, np.ndarray], truth: np.ndarray, valid: np.ndarray, tasks: Sequence[str] | None = None
) -> dict[str, Any]:
    """{method: {"overall": summarize(...), "per_task": {...}}} for each method's (N, K, T, 8) samples."""
    out: dict[str, Any] = {}
    for name, s in methods.items():
        out[name] = {"overall": summarize(s, truth, valid)}
        if tasks is not None:
            out[name]["per_task"] = per_task(s, truth, valid, tasks)
    return out


def beats(table: dict[str, Any], method: str, others: Sequence[str],
          metrics: Sequence[str] = ("ade_best", "ade_mean", "start_mean")) -> dict[str, bool]:
    """Whether ``method`` is strictly lower than every one of ``others`` on each metric."""
    m = table[method]["overall"]
    return {k: all(m[k] < table[o]["overall"][k] for o in others) for k in metrics}


def markdown(table: dict[str, Any], k: int, title: str = "Forecasting on validation clips") -> str:
    """The comparison as Markdown: overall table, then per-task best-of-K / mean ADE."""
    cols = ["ade_best", "ade_mean", "fde_best", "fde_mean", "start_mean", "start_best",
            "rot_best_deg", "rot_mean_deg", "spread"]
    lines = [f"## {title}", "", f"K = {k} samples per clip for every method; positions in normalised image coordinates.", "",
             "| method | clips | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for name, r in table.items():
        o = r["overall"]
        lines.append(f"| {name} | {o['clips']} | " + " | ".join(f"{o[c]:.4f}" for c in cols) + " |")
    tasks = sorted({t for r in table.values() for t in r.get("per_task", {})})
    if tasks:
        lines += ["", "### Per task: best-of-K ADE / mean ADE", "",
                  "| task | " + " | ".join(table) + " |", "|---|" + "---|" * len(table)]
        for t in tasks:
            cells = []
            for r in table.values():
                p = r.get("per_task", {}).get(t)
                cells.append(f"{p['ade_best']:.3f} / {p['ade_mean']:.3f}" if p else "–")
            lines.append(f"| {t} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def start_point_error(starts: np.ndarray, true_xy: np.ndarray) -> dict[str, float]:
    """Start-point error of sampled h_1 (N, K, 8 or more) against true palm starts (N, 2): best and mean."""
    d = np.linalg.norm(np.asarray(starts, np.float64)[..., :2] - np.asarray(true_xy, np.float64)[:, None], axis=-1)
    return {"start_best": float(d.min(1).mean()), "start_mean": float(d.mean(1).mean()), "clips": int(len(d))}


# ------------------------------------------------------------------------ goal ablation


def shuffled_rows(n: int, seed: int) -> np.ndarray:
    """A seeded permutation of range(n) with no fixed point (n >= 2): every clip gets another clip's goal."""
    if n < 2:
        raise EvaluationError(f"a goal shuffle needs at least 2 clips, got {n}")
    order = np.random.default_rng(seed).permutation(n)
    out = np.empty(n, np.int64)
    out[order] = np.roll(order, -1)  # a cycle through a random order: nobody keeps their own
    return out


def goal_ablation(model, first: np.ndarray, goal: np.ndarray, truth: np.ndarray, valid: np.ndarray,
                  k: int, seed: int, own: np.ndarray | None = None) -> dict[str, dict[str, float]]:
    """summarize() of a goal model's samples with each clip's own goal and with another clip's.

    ``own``: the samples with their own goals when the caller has drawn them already
    (``model.sample_batch(first, goal, k, seed)``). If the two agree, the model ignores
    its goal; a gap on training clips that closes on validation clips says it learned
    those goals rather than how to read one.
    """
    perm = shuffled_rows(len(first), seed)
    own = model.sample_batch(first, goal, k, seed) if own is None else own
    return {"own_goal": summarize(own, truth, valid),
            "other_goal": summarize(model.sample_batch(first, goal[perm], k, seed), truth, valid)}


def goal_ablation_markdown(ablation: dict[str, dict[str, dict[str, float]]]) -> str:
    """The ablation per split as a Markdown table."""
    cols = ("ade_best", "ade_mean", "start_mean")
    lines = ["| clips | goal given | n | " + " | ".join(cols) + " |", "|---|---|---|" + "---|" * len(cols)]
    for split, res in ablation.items():
        for name, label in (("own_goal", "its own"), ("other_goal", "another clip's")):
            r = res[name]
            lines.append(f"| {split} | {label} | {r['clips']} | " + " | ".join(f"{r[c]:.4f}" for c in cols) + " |")
    return "\n".join(lines) + "\n"

