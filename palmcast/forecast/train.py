"""Training the trajectory model: AdamW, warmup + cosine schedule, seeded and resumable.

Determinism: ``torch.use_deterministic_algorithms(True)``; the batch order of
epoch e comes from a generator seeded with (seed, e), and the global RNG (dropout,
the CVAE's reparameterisation noise) is reseeded at the start of each epoch. So an
epoch depends only on the weights and optimiser state it starts from, which the
per-epoch training state holds: a run interrupted after epoch e and resumed gives
the byte-identical checkpoint of an uninterrupted run.

Devices (``device``: auto, cpu, cuda, cuda:N; `palmcast.runtime.device`): the model is built
and its normaliser fitted on the CPU, then moved, so every device starts from the same
weights. On CUDA the forward pass runs under bf16 autocast (the loss in float32),
float32 matmuls use TF32, AdamW is fused, and batches are gathered by DataLoader
workers into pinned memory; ``compile`` wraps the model in ``torch.compile``. On the
CPU the same loop runs without workers and with none of those settings, so its
results are those of the CPU-only code. Deterministic on one device: the same batch
order, the same seeds, ``torch.use_deterministic_algorithms(True)`` (on CUDA with
cuBLAS's fixed workspace and cuDNN's autotuner off); with ``compile`` Inductor's
generated kernels are deterministic for one GPU and torch version, but not promised.
A state saved on one device resumes on another (its tensors load through the CPU).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
from collections.abc import Callable, Iterable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from palmcast.config import strict_from_dict
from palmcast.errors import PalmcastError
from palmcast.forecast.model import ModelConfig, ModelError, TrajectoryModel
from palmcast.geometry.deltas import to_deltas
from palmcast.runtime.device import configure, fits_in_memory, loader_workers, resolve_device

STATE_FORMAT = "palmcast.train_state/2"
SELECT = ("last", "best_val", "best_start")
START_SAMPLES = 4  # prior samples per validation clip for select: best_start


class TrainError(PalmcastError, ValueError):
    """Training data or settings that cannot be used; the message says what is valid."""


@dataclass
class TrainConfig:
    epochs: int = 30
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup_frac: float = 0.05  # of all steps, linear warmup, then cosine to lr * min_lr_frac
    min_lr_frac: float = 0.05
    grad_clip: float = 1.0
    seed: int = 0
    fraction: float = 1.0  # of the training clips, a seeded subset (the paper's 30% variants)
    subset_seed: int = 0  # the same subset for every variant with the same fraction
    threads: int = 1
    # the weights returned: the last epoch's, best_val (lowest validation loss) or best_start (lowest
    # validation start error: what a trial needs first, docs/model.md "Model selection")
    select: str = "last"

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "threads"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise TrainError(f"TrainConfig.{name}={v!r}: must be a positive int")
        if not 0.0 < float(self.fraction) <= 1.0:
            raise TrainError(f"TrainConfig.fraction={self.fraction!r}: must be in (0, 1]")
        if float(self.lr) <= 0:
            raise TrainError(f"TrainConfig.lr={self.lr!r}: must be > 0")
        if not 0.0 <= float(self.warmup_frac) < 1.0:
            raise TrainError(f"TrainConfig.warmup_frac={self.warmup_frac!r}: must be in [0, 1)")
        if self.select not in SELECT:
            raise TrainError(f"TrainConfig.select={self.select!r}: must be one of {', '.join(SELECT)}")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        return strict_from_dict(cls, d, TrainError, "train keys")


@dataclass
class Dataset:
    """Training tensors: tokens (N, L, C), optional goal tokens, targets h1 (N, 8), deltas (N, T-1, 8), mask (N, T)."""

    first: np.ndarray
    goal: np.ndarray | None
    h1: np.ndarray
    deltas: np.ndarray
    mask: np.ndarray
    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # rows of the source arrays

    def __len__(self) -> int:
        return len(self.h1)


def prepare_targets(traj: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, T, 8) poses + (N, T) validity -> h1 (N, 8), deltas a_2..a_T (N, T-1, 8), mask (N, T).

    mask[:, 0] = valid h_1; mask[:, t] = valid h_t and h_{t-1} (a delta needs both ends).
    Missing poses are filled from the nearest earlier (else later) valid pose so ⊖ is defined;
    the mask keeps them out of the loss.
    """
    traj = np.asarray(traj, np.float64)
    valid = np.asarray(valid, bool) & np.all(np.isfinite(traj), axis=-1)
    if traj.ndim != 3 or traj.shape[-1] != 8 or valid.shape != traj.shape[:2]:
        raise TrainError(f"trajectories must be (N, T, 8) with valid (N, T); got {traj.shape}, {valid.shape}")
    filled = traj.copy()
    steps = np.arange(traj.shape[1])
    for n in np.flatnonzero(~valid.all(1)):
        idx = np.flatnonzero(valid[n])
        if len(idx) == 0:
            filled[n] = np.array([0.5, 0.5, 1.0, 0, 0, 0, 0, 0])
        else:  # nearest valid step (earlier on ties)
            filled[n] = traj[n, idx[np.abs(steps[:, None] - idx[None]).argmin(1)]]
    filled[..., 2] = np.maximum(filled[..., 2], 1e-6)
    h1, deltas = to_deltas(filled)
    mask = np.concatenate([valid[:, :1], valid[:, 1:] & valid[:, :-1]], axis=1)
    return h1, deltas, mask


def subset_rows(n: int, fraction: float, seed: int) -> np.ndarray:
    """A seeded subset of round(fraction * n) row indices (sorted), at least one."""
    if fraction >= 1.0:
        return np.arange(n)
    k = max(1, int(round(fraction * n)))
    return np.sort(np.random.default_rng(seed).permutation(n)[:k])


def make_dataset(
    first: np.ndarray, goal: np.ndarray | None, traj: np.ndarray, valid: np.ndarray, rows: np.ndarray
) -> Dataset:
    """Select ``rows``, derive delta targets, and drop clips without a single valid label."""
    h1, deltas, mask = prepare_targets(traj[rows], valid[rows])
    keep = mask.any(1)
    rows = rows[keep]
    return Dataset(
        first=first[rows], goal=None if goal is None else goal[rows],
        h1=h1[keep], deltas=deltas[keep], mask=mask[keep], rows=rows,
    )


def lr_at(step: int, total: int, cfg: TrainConfig) -> float:
    """Linear warmup over warmup_frac of the steps, then cosine decay to min_lr_frac * lr."""
    warm = max(1, int(cfg.warmup_frac * total))
    if step < warm:
        return cfg.lr * (step + 1) / warm
    p = (step - warm) / max(1, total - warm)
    return cfg.lr * (cfg.min_lr_frac + (1 - cfg.min_lr_frac) * 0.5 * (1 + math.cos(math.pi * p)))


class Batches(torch.utils.data.Dataset):
    """Item i: the clips ``batches[i]`` as stored (tokens stay float16 until they reach the device).

    A map-style dataset of whole batches, so DataLoader workers gather one batch per
    item (``batch_size=None``) in the order given.
    """

    def __init__(self, ds: Dataset, batches: list[np.ndarray]):
        self.ds, self.batches = ds, batches

    def __len__(self) -> int:
        return len(self.batches)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        idx, ds = self.batches[i], self.ds
        out = {"first": torch.from_numpy(ds.first[idx]),  # (B, L, C)
               "h1": torch.from_numpy(ds.h1[idx].astype(np.float32)),  # (B, P)
               "deltas": torch.from_numpy(ds.deltas[idx].astype(np.float32)),  # (B, T-1, P)
               "mask": torch.from_numpy(ds.mask[idx])}  # (B, T)
        if ds.goal is not None:
            out["goal"] = torch.from_numpy(ds.goal[idx])
        return out


def _on_device(b: dict[str, torch.Tensor], model: TrajectoryModel, dev: torch.device) -> tuple[torch.Tensor | None, ...]:
    """A gathered batch -> the model's (first, goal, u, mask) on ``dev``, tokens as float32."""
    nb = dev.type == "cuda"  # from pinned memory the copy overlaps the previous step
    first = b["first"].to(dev, non_blocking=nb).float()
    goal = b["goal"].to(dev, non_blocking=nb).float() if "goal" in b else None
    u = model.standardise(b["h1"].to(dev, non_blocking=nb), b["deltas"].to(dev, non_blocking=nb))  # (B, T, P)
    return first, goal, u, b["mask"].to(dev, non_blocking=nb)


def _autocast(dev: torch.device) -> AbstractContextManager[Any]:
    """bf16 autocast for the Transformer on CUDA (the CVAE head returns float32); nothing on the CPU."""
    return torch.autocast("cuda", dtype=torch.bfloat16) if dev.type == "cuda" else nullcontext()


def _loader(ds: Dataset, batches: list[np.ndarray], dev: torch.device, workers: int) -> torch.utils.data.DataLoader:
    # its own generator: a DataLoader draws a base seed, which must not come from the global RNG
    return torch.utils.data.DataLoader(
        Batches(ds, batches), batch_size=None, shuffle=False, num_workers=workers,
        pin_memory=dev.type == "cuda", generator=torch.Generator().manual_seed(0),
        prefetch_factor=4 if workers else None,
    )


@torch.no_grad()
def evaluate_loss(model: TrajectoryModel, ds: Dataset, batch_size: int, seed: int) -> dict[str, float]:
    """Teacher-forced loss on a dataset in eval mode (fixed posterior noise seed), on the model's device."""
    dev = model.start_mean.device
    model.eval()
    totals = {"loss": 0.0, "recon": 0.0, "kl": 0.0}
    batches = Batches(ds, [np.arange(s, min(s + batch_size, len(ds))) for s in range(0, len(ds), batch_size)])
    with torch.random.fork_rng(devices=[dev] if dev.type == "cuda" else []):
        torch.manual_seed(seed)
        for i in range(len(batches)):
            with _autocast(dev):
                out = model(*_on_device(batches[i], model, dev))
            for k in totals:
                totals[k] += float(out[k]) * len(batches.batches[i])
    model.train()
    return {k: v / max(1, len(ds)) for k, v in totals.items()}


def start_error(model: TrajectoryModel, ds: Dataset, seed: int) -> float:
    """Mean image distance of sampled starts h_1 (``START_SAMPLES`` prior draws per clip at the model's
    temperature) from the labelled ones, over the clips whose h_1 is labelled: the forecast's first link."""
    keep = ds.mask[:, 0]
    if not keep.any():
        return float("inf")
    goal = ds.goal[keep] if (ds.goal is not None and model.cfg.goal) else None
    traj = model.sample_batch(ds.first[keep], goal, START_SAMPLES, seed)  # (n, K, T, 8); restores train mode
    return float(np.linalg.norm(traj[:, :, 0, :2] - ds.h1[keep, None, :2], axis=-1).mean())


def _key(model_cfg: ModelConfig, train_cfg: TrainConfig, ds: Dataset) -> str:
    """What a saved training state must match to be resumed."""
    h = hashlib.sha256(json.dumps([asdict(model_cfg), asdict(train_cfg)], sort_keys=True).encode())
    for arr in (ds.first, ds.h1, ds.deltas, ds.mask):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def _save_state(path: Path, state: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)  # atomic: a kill leaves the previous epoch's state intact


def train_model(
    model_cfg: ModelConfig,
    train_cfg: TrainConfig,
    train_ds: Dataset,
    val_ds: Dataset | None = None,
    state_path: Path | None = None,
    log: Callable[[str], None] | None = None,
    progress: Callable[[range], Iterable[int]] | None = None,
    device: str | torch.device = "auto",
    compile: bool = False,
    workers: int | None = None,
) -> tuple[TrajectoryModel, list[dict[str, float]]]:
    """Train (or resume) and return the model (on ``device``) and one history row per epoch.

    ``state_path``: where the per-epoch training state (model, optimiser, history) is
    kept; if it holds a state for the same configs and data, training resumes after
    its last completed epoch (whatever device wrote it). ``progress`` wraps the epochs (``ctx.progress``:
    the run shows epochs done, rate and ETA). ``device``: auto, cpu, cuda or cuda:N; ``compile``:
    torch.compile the model; ``workers``: DataLoader workers (None: none on the CPU, sized to the
    machine on CUDA).
    """
    if len(train_ds) == 0:
        raise TrainError("no training clips with valid labels")
    if model_cfg.goal and train_ds.goal is None:
        raise TrainError("goal-conditioned training needs goal tokens (features goal.npy)")
    if train_cfg.select != "last" and (val_ds is None or not len(val_ds)):
        raise TrainError(f"train.select: {train_cfg.select} needs validation clips with labels; use last")
    dev = device if isinstance(device, torch.device) else resolve_device(device, "train.device")
    configure(dev)
    workers = loader_workers(dev) if workers is None else int(workers)
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(train_cfg.threads)
    torch.manual_seed(train_cfg.seed)
    model = TrajectoryModel(model_cfg)
    model.set_normalizer(train_ds.h1, train_ds.deltas, train_ds.mask, train_ds.first)
    model.to(dev)
    decay = [p for n, p in model.named_parameters() if p.ndim >= 2 and "pos" not in n and "kind" not in n]
    no_decay = [p for n, p in model.named_parameters() if not (p.ndim >= 2 and "pos" not in n and "kind" not in n)]
    opt = torch.optim.AdamW(
        [{"params": decay, "weight_decay": train_cfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}],
        lr=train_cfg.lr, betas=(0.9, 0.99), fused=True if dev.type == "cuda" else None,
    )
    step_fn = torch.compile(model) if compile else model
    n = len(train_ds)
    bs = min(train_cfg.batch_size, n)
    steps_per_epoch = n // bs  # drop the ragged last batch: every step sees bs clips
    total = steps_per_epoch * train_cfg.epochs
    key = _key(model_cfg, train_cfg, train_ds)
    history: list[dict[str, float]] = []
    start_epoch = 0
    best: dict[str, Any] | None = None  # select: best_val: the selected epoch and its weights (on the CPU)
    if state_path is not None and state_path.is_file():
        try:
            st = torch.load(state_path, map_location="cpu", weights_only=True)
        except Exception:  # noqa: BLE001 - an unreadable state is ignored, training restarts
            st = None
        if isinstance(st, dict) and st.get("format") == STATE_FORMAT and st.get("key") == key:
            model.load_state_dict(st["model"])
            opt.load_state_dict(st["optimizer"])
            history = [dict(r) for r in st["history"]]
            start_epoch = int(st["epoch"])
            best = st.get("best")
            if log:
                log(f"resuming after epoch {start_epoch} from {state_path}")
    model.train()
    epochs = range(start_epoch, train_cfg.epochs)
    for epoch in progress(epochs) if progress is not None else epochs:
        torch.manual_seed(train_cfg.seed * 100_003 + epoch)
        order = np.random.default_rng([train_cfg.seed, epoch]).permutation(n)
        batches = [order[i * bs : (i + 1) * bs] for i in range(steps_per_epoch)]
        parts: dict[str, list[torch.Tensor]] = {"loss": [], "recon": [], "kl": []}
        with fits_in_memory(dev, "train.train.batch_size", bs):
            for i, b in enumerate(_loader(train_ds, batches, dev, workers)):
                step = epoch * steps_per_epoch + i
                lr = lr_at(step, total, train_cfg)
                for g in opt.param_groups:
                    g["lr"] = lr
                with _autocast(dev):
                    out = step_fn(*_on_device(b, model, dev))
                opt.zero_grad(set_to_none=True)
                out["loss"].backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), train_cfg.grad_clip)
                opt.step()
                for k in parts:  # kept on the device: no synchronisation per step
                    parts[k].append(out[k].detach())
            sums = {k: sum(torch.stack(v).tolist()) for k, v in parts.items()}  # summed in step order, as floats
            row = {"epoch": epoch + 1, "lr": lr, **{f"train_{k}": v / steps_per_epoch for k, v in sums.items()}}
            if val_ds is not None and len(val_ds):
                row.update({f"val_{k}": v for k, v in evaluate_loss(model, val_ds, bs, train_cfg.seed).items()})
                if train_cfg.select == "best_start":
                    row["val_start"] = start_error(model, val_ds, train_cfg.seed)
        history.append(row)
        if log:
            log(" ".join(f"{k}={v:.4g}" for k, v in row.items()))
        if train_cfg.select != "last" and selected_epoch(history, train_cfg.select) == epoch + 1:
            best = {"epoch": epoch + 1, "model": {k: v.detach().to("cpu", copy=True) for k, v in model.state_dict().items()}}
        if state_path is not None:
            _save_state(state_path, {
                "format": STATE_FORMAT, "key": key, "epoch": epoch + 1, "history": history,
                "model": model.state_dict(), "optimizer": opt.state_dict(), "best": best,
            })
    if best is not None:  # select: best_val or best_start (validation clips are checked above)
        model.load_state_dict(best["model"])
        if log:
            figure = "val_start" if train_cfg.select == "best_start" else "val_loss"
            log(f"selected epoch {best['epoch']} of {len(history)} "
                f"(lowest {figure} {history[best['epoch'] - 1][figure]:.4g})")
    model.eval()
    return model, history


def selected_epoch(history: list[dict[str, float]], select: str) -> int:
    """The epoch whose weights ``train_model`` returns (1-based): the last, or the first with the lowest
    val_loss (best_val) or val_start (best_start). The one rule: ``train_model`` keeps an epoch's weights
    when this names it."""
    if select in ("best_val", "best_start"):
        figure = "val_loss" if select == "best_val" else "val_start"
        return min(history, key=lambda r: (r[figure], r["epoch"]))["epoch"]
    return history[-1]["epoch"]


def write_history(history: list[dict[str, float]], csv_path: Path, png_path: Path) -> None:
    """loss.csv (one row per epoch) and loss.png (train and validation curves)."""
    if not history:
        raise TrainError("empty training history")
    cols = list(history[0])
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for r in history:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]) for k in cols})
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [r["epoch"] for r in history]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    for ax, part in zip(axes, ("loss", "recon", "kl"), strict=True):
        for split in ("train", "val"):
            if f"{split}_{part}" in history[0]:
                ax.plot(epochs, [r[f"{split}_{part}"] for r in history], label=split)
        ax.set_title(part)
        ax.set_xlabel("epoch")
        ax.legend()
    fig.tight_layout()
    fig.savefig(png_path, dpi=80, metadata={"Software": None})
    plt.close(fig)


# ------------------------------------------------------------------- the study's arrays


VAL_SPLITS = ("validation", "val")


@dataclass
class Study:
    """Features and labels of all clips, row-aligned: tokens (N, L, C), traj (N, T, 8), valid (N, T)."""

    first: np.ndarray
    goal: np.ndarray
    traj: np.ndarray
    valid: np.ndarray
    clips: list[dict[str, str]]

    def rows(self, splits: tuple[str, ...]) -> np.ndarray:
        return np.asarray([i for i, r in enumerate(self.clips) if r.get("split", "") in splits], np.int64)


def load_study(features_dir: Path, labels_dir: Path) -> Study:
    """Read features' first/goal/index and labels' trajectories/valid/clips.csv; check they align."""
    with open(labels_dir / "clips.csv", newline="", encoding="utf-8") as f:
        clips = list(csv.DictReader(f))
    with open(features_dir / "index.csv", newline="", encoding="utf-8") as f:
        ids = [r["clip_id"] for r in csv.DictReader(f)]
    if ids != [r["clip_id"] for r in clips]:
        raise TrainError(f"{features_dir / 'index.csv'}: clip ids differ from {labels_dir / 'clips.csv'} "
                         "(features must be computed from these labels)")
    study = Study(
        first=np.load(features_dir / "first.npy"), goal=np.load(features_dir / "goal.npy"),
        traj=np.load(labels_dir / "trajectories.npy"), valid=np.load(labels_dir / "valid.npy"), clips=clips,
    )
    n = len(clips)
    for name in ("first", "goal", "traj", "valid"):
        if len(getattr(study, name)) != n:
            raise TrainError(f"{name} has {len(getattr(study, name))} rows, clips.csv has {n}")
    return study


def split_datasets(study: Study, goal: bool, cfg: TrainConfig) -> tuple[Dataset, Dataset]:
    """Training set (split 'train', then the seeded ``fraction`` subset) and validation set."""
    train_rows = study.rows(("train",))
    if len(train_rows) == 0:
        splits = sorted({r.get("split", "") for r in study.clips})
        raise TrainError(f"no clips with split 'train' in clips.csv (splits present: {splits})")
    train_rows = train_rows[subset_rows(len(train_rows), cfg.fraction, cfg.subset_seed)]
    g = study.goal if goal else None
    return (make_dataset(study.first, g, study.traj, study.valid, train_rows),
            make_dataset(study.first, g, study.traj, study.valid, study.rows(VAL_SPLITS)))


__all__ = [
    "Dataset",
    "Study",
    "load_study",
    "split_datasets",
    "ModelError",
    "TrainConfig",
    "TrainError",
    "evaluate_loss",
    "lr_at",
    "make_dataset",
    "prepare_targets",
    "subset_rows",
    "train_model",
    "write_history",
]
