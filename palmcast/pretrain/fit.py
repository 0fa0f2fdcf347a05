"""Pretraining the world backbone on the corpus: dense kind, part and depth labels, nothing else.

The trunk starts from the packaged ImageNet MobileNetV2 (``init: imagenet``) or from a seeded
random initialisation (``init: none``); its first ``freeze`` blocks stay as initialised (with
ImageNet weights: low-level filters that need no relearning). Loss per pixel at stride 8:
cross-entropy on kinds and on parts (handles and knobs are small: their classes are weighted
``part_weight``), plus an L1 loss on log depth; padding (``IGNORE``) counts nowhere. Augmentation:
horizontal flips (the corpus itself draws colours, lights and cameras at random).

The frozen blocks' output is computed once per image and flip (in eval mode, so their
BatchNorm statistics stay ImageNet's) and cached: an epoch then costs only the trained blocks.

Held out: the last ``holdout`` fraction of the corpus's scenes (whole scenes, so no view of a
held-out scene is trained on). Metrics: IoU of each part and kind on the held-out renders, and
their means. Deterministic on one machine: seeded batches and augmentation, deterministic
algorithms, pinned threads.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from palmcast.errors import PalmcastError
from palmcast.features.backbones import load_weights
from palmcast.features.extract import IMAGENET_MEAN, IMAGENET_STD
from palmcast.features.weights import resolve_weights
from palmcast.features.world_net import NUM_KINDS, NUM_PARTS, WorldNet
from palmcast.pretrain.labels import IGNORE, KINDS, PARTS

INITS = ("imagenet", "none")


class PretrainError(PalmcastError, ValueError):
    """A pretraining parameter or input that cannot be used; the message names it."""


@dataclass(frozen=True)
class PretrainParams:
    """``pretrain.*``: the training of the world backbone (see the module docstring)."""

    init: str = "imagenet"
    freeze: int = 7  # trunk blocks features.0..freeze-1 kept as initialised
    epochs: int = 8
    batch_size: int = 16
    lr: float = 0.002
    weight_decay: float = 1e-4
    part_weight: float = 4.0  # loss weight of the handle and knob classes
    depth_weight: float = 0.5
    holdout: float = 0.15
    seed: int = 0
    threads: int = 2

    def __post_init__(self) -> None:
        if self.init not in INITS:
            raise PretrainError(f"pretrain.init={self.init!r}: valid: {', '.join(INITS)}")
        if not isinstance(self.freeze, int) or not 0 <= self.freeze <= 7:
            raise PretrainError(f"pretrain.freeze={self.freeze!r}: must be an int in [0, 7]")
        if not 0.0 < self.holdout < 1.0:
            raise PretrainError(f"pretrain.holdout={self.holdout!r}: must be in (0, 1)")
        for name in ("epochs", "batch_size", "threads"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise PretrainError(f"pretrain.{name}={v!r}: must be an int >= 1")

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> PretrainParams:
        known = {f.name for f in fields(cls)}
        bad = sorted(set(params) - known)
        if bad:
            raise PretrainError(f"pretrain.{bad[0]}: unknown parameter; valid: {', '.join(sorted(known))}")
        return cls(**params)


def split_scenes(scenes: np.ndarray, holdout: float) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of the training and held-out images: the last ``holdout`` of the scene ids held out."""
    ids = np.unique(scenes)
    cut = ids[int(round(len(ids) * (1 - holdout)))] if len(ids) > 1 else ids[-1] + 1
    return np.flatnonzero(scenes < cut), np.flatnonzero(scenes >= cut)


def normalise(images: np.ndarray) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float32 with the ImageNet mean and std (as the features stage)."""
    x = torch.from_numpy(np.ascontiguousarray(images)).float().div_(255.0)
    x = (x - torch.tensor(IMAGENET_MEAN)) / torch.tensor(IMAGENET_STD)
    return x.permute(0, 3, 1, 2).contiguous()


@torch.inference_mode()
def frozen_stem(model: WorldNet, images: np.ndarray, freeze: int, batch: int = 32) -> torch.Tensor:
    """The frozen blocks' output (N, 2, C, h, w) float16 of each image and its mirror image."""
    out = []
    for i in range(0, len(images), batch):
        x = normalise(images[i : i + batch])
        both = torch.stack([x, x.flip(3)], 1).flatten(0, 1)
        out.append(model.features[:freeze](both).half().unflatten(0, (-1, 2)))
    return torch.cat(out)


def build_model(p: PretrainParams) -> WorldNet:
    torch.manual_seed(p.seed)
    model = WorldNet()
    if p.init == "imagenet":
        path, _ = resolve_weights("packaged")
        trunk = torch.load(path, map_location="cpu", weights_only=True)
        missing = model.load_state_dict({k: v for k, v in trunk.items()
                                         if k.startswith("features.") and int(k.split(".")[1]) < 14}, strict=False)
        if any(k.startswith("features.") for k in missing.missing_keys):
            raise PretrainError(f"{path}: the ImageNet checkpoint lacks trunk weights {missing.missing_keys[:3]}")
    for i in range(p.freeze):
        model.features[i].requires_grad_(False)
    return model


def _loss(model: WorldNet, x: torch.Tensor, kinds: torch.Tensor, parts: torch.Tensor, depth: torch.Tensor,
          p: PretrainParams) -> torch.Tensor:
    k_logits, p_logits, log_d = model(x, p.freeze)
    w = torch.ones(NUM_PARTS)
    w[1:3] = p.part_weight
    loss = F.cross_entropy(k_logits, kinds.long(), ignore_index=IGNORE) \
        + F.cross_entropy(p_logits, parts.long(), weight=w, ignore_index=IGNORE)
    valid = depth > 0
    if valid.any():
        loss = loss + p.depth_weight * (log_d[valid] - depth[valid].float().log()).abs().mean()
    return loss


def pretrain(corpus: dict[str, np.ndarray], scenes: np.ndarray, p: PretrainParams,
             progress: Callable[[Iterable[int]], Iterable[int]] = lambda it: it) -> tuple[WorldNet, dict[str, Any]]:
    """Train on the corpus's training scenes; returns the model (eval mode, frozen) and the metrics."""
    torch.set_num_threads(p.threads)
    torch.use_deterministic_algorithms(True)
    train_rows, held_rows = split_scenes(scenes, p.holdout)
    model = build_model(p)
    params = [q for q in model.parameters() if q.requires_grad]
    opt = torch.optim.AdamW(params, lr=p.lr, weight_decay=p.weight_decay)
    steps = p.epochs * -(-len(train_rows) // p.batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, p.lr, total_steps=steps, pct_start=0.1)
    model.eval()
    stem = frozen_stem(model, corpus["images"][train_rows], p.freeze)  # rows in train_rows' order
    labels = [np.ascontiguousarray(corpus[n][train_rows][:, 4::8, 4::8]) for n in ("kinds", "parts", "depth")]
    losses = []
    for epoch in progress(range(p.epochs)):
        rng = np.random.default_rng([p.seed, epoch])
        order = rng.permutation(len(train_rows))
        model.train()
        for m in model.features[: p.freeze].modules():
            m.eval()  # frozen: their BatchNorm keeps its statistics
        for i in range(0, len(order), p.batch_size):
            rows = np.sort(order[i : i + p.batch_size])
            flip = rng.random(len(rows)) < 0.5
            x = stem[rows, flip.astype(np.int64)].float()
            k, pa, d = (torch.from_numpy(np.where(flip[:, None, None], a[rows][:, :, ::-1], a[rows])) for a in labels)
            loss = _loss(model, x, k, pa, d, p)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
    model.eval().requires_grad_(False)
    metrics = {"train_images": int(len(train_rows)), "heldout_images": int(len(held_rows)),
               "final_loss": round(float(np.mean(losses[-10:])), 4),
               "heldout": dense_scores(model, corpus["images"][held_rows], corpus["kinds"][held_rows],
                                       corpus["parts"][held_rows])}
    return model, metrics


@torch.inference_mode()
def predict(model: WorldNet, images: np.ndarray, batch: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """Stride-8 kind and part probabilities (N, K, h, w) float32 of canvas images (N, H, W, 3) uint8."""
    kinds, parts = [], []
    for i in range(0, len(images), batch):
        k, pa, _ = model(normalise(images[i : i + batch]))
        kinds.append(k.softmax(1).numpy())
        parts.append(pa.softmax(1).numpy())
    return np.concatenate(kinds), np.concatenate(parts)


def iou(pred: np.ndarray, truth: np.ndarray, classes: int) -> list[float | None]:
    """Per-class intersection over union (None where the class is absent from both)."""
    valid = truth != IGNORE
    out: list[float | None] = []
    for c in range(classes):
        a, b = (pred == c) & valid, (truth == c) & valid
        union = int((a | b).sum())
        out.append(round(float((a & b).sum() / union), 4) if union else None)
    return out


def dense_scores(model: WorldNet, images: np.ndarray, kinds: np.ndarray, parts: np.ndarray) -> dict[str, Any]:
    """IoU per part and kind at stride 8, and the means over the foreground classes present."""
    k_prob, p_prob = predict(model, images)
    k_iou = iou(k_prob.argmax(1), kinds[:, 4::8, 4::8], NUM_KINDS)
    p_iou = iou(p_prob.argmax(1), parts[:, 4::8, 4::8], NUM_PARTS)
    fg = [v for v in p_iou[1:] if v is not None]
    kf = [v for v in k_iou[1:] if v is not None]
    return {"images": int(len(images)),
            "part_iou": dict(zip(PARTS, p_iou, strict=True)), "kind_iou": dict(zip(KINDS, k_iou, strict=True)),
            "handle_iou": p_iou[1], "mean_part_iou": round(float(np.mean(fg)), 4) if fg else None,
            "mean_kind_iou": round(float(np.mean(kf)), 4) if kf else None}


def save(model: WorldNet, path: Path) -> None:
    """The checkpoint: a plain state dict (loads with ``weights_only=True``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({k: v.contiguous() for k, v in model.state_dict().items()}, path)


def load(path: Path) -> WorldNet:
    model = WorldNet()
    load_weights(model, path)
    return model.eval().requires_grad_(False)
