"""Can a localiser trained on the human clips find the contact in the robot's view?

Opening a handle needs the forecast's start within about 0.02 of the image (the
deploy probe). The trajectory model reads frozen 4x7 tokens; before asking it for
that precision, ask whether *any* head trained for the job gets there. A heatmap
over a backbone's stride-16 map (linear, or a small conv head, optionally with the
backbone's last stride-16 blocks fine-tuned) is trained on the human clips' first
frames to point at the contact, h_K in o_1's coordinates. Each frame comes with
moved and zoomed copies (the label moved with it): in egocentric clips the head looks
at the object, so without them "the image centre" would already be the answer. The
localiser is read out by soft-argmax and scored against a constant (the training
mean). ``scripts/contact_probe.py`` runs it on a study and on the robot's initial
images (scored against the oracle's contact pixel).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import nn

from palmcast.errors import PalmcastError

HEADS = ("linear", "conv")


class ProbeError(PalmcastError, ValueError):
    """An argument or input the contact probe cannot use; the message says what is valid."""


@dataclass(frozen=True)
class Moves:
    """The random similarity transforms applied to training frames: zoom, then shift."""

    min_scale: float = 0.5  # < 1 zooms out (the robot's camera stands twice as far as a head)
    max_scale: float = 1.1
    shift: float = 0.25  # of the width / height, each way
    margin: float = 0.05  # a moved label must stay this far inside the image


def move_frame(img: np.ndarray, xy: np.ndarray, rng: np.random.Generator, moves: Moves = Moves()):
    """One moved copy of ``img`` (H, W, 3) and its label ``xy`` (normalised); None if the label leaves."""
    H, W = img.shape[:2]
    s = rng.uniform(moves.min_scale, moves.max_scale)
    t = rng.uniform(-moves.shift, moves.shift, 2) * (W, H)
    c = np.array([W / 2, H / 2])
    M = np.array([[s, 0.0, (1 - s) * c[0] + t[0]], [0.0, s, (1 - s) * c[1] + t[1]]])
    moved = (s * (np.asarray(xy, float) * (W, H) - c) + c + t) / (W, H)
    if not ((moves.margin < moved) & (moved < 1 - moves.margin)).all():
        return None
    out = cv2.warpAffine(img, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=(127, 127, 127))
    return out, moved


def moved_copies(img: np.ndarray, xy: np.ndarray, rng: np.random.Generator, n: int,
                 moves: Moves = Moves()) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``img`` itself, then up to ``n`` moved copies (fewer when the label keeps leaving)."""
    imgs, labels = [img], [np.asarray(xy, float)]
    for _ in range(20 * n):
        if len(imgs) > n:
            break
        got = move_frame(img, xy, rng, moves)
        if got is not None:
            imgs.append(got[0])
            labels.append(got[1])
    return imgs, labels


def cell_centres(h: int, w: int) -> torch.Tensor:
    """(h*w, 2) normalised (x, y) centres of a row-major h x w map."""
    cy, cx = torch.meshgrid((torch.arange(h) + 0.5) / h, (torch.arange(w) + 0.5) / w, indexing="ij")
    return torch.stack([cx.flatten(), cy.flatten()], 1)


class HeatmapLocaliser(nn.Module):
    """Optional trainable backbone blocks -> per-cell score -> softmax -> soft-argmax (x, y)."""

    def __init__(self, channels: int, head: str = "linear", blocks: nn.Module | None = None, dropout: float = 0.3):
        super().__init__()
        if head not in HEADS:
            raise ProbeError(f"head {head!r}; valid: {', '.join(HEADS)}")
        self.blocks = blocks if blocks is not None else nn.Identity()
        self.register_buffer("mean", torch.zeros(1, channels, 1, 1))
        self.register_buffer("std", torch.ones(1, channels, 1, 1))
        layers: list[nn.Module] = [nn.Dropout(dropout)]
        if head == "conv":
            layers += [nn.Conv2d(channels, 64, 3, padding=1), nn.BatchNorm2d(64), nn.ReLU(), nn.Dropout(dropout)]
        layers.append(nn.Conv2d(64 if head == "conv" else channels, 1, 1))
        self.head = nn.Sequential(*layers)

    def forward(self, maps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, C, h, w) maps -> (B, h*w) logits and (B, 2) expected (x, y) under their softmax."""
        x = self.blocks(maps)
        logits = self.head((x - self.mean) / self.std).flatten(1)
        return logits, logits.softmax(1) @ cell_centres(*x.shape[-2:])


def _soft_target(xy: torch.Tensor, centres: torch.Tensor, h: int, w: int, sigma: float = 0.5) -> torch.Tensor:
    d2 = (((centres[None] - xy[:, None]) * torch.tensor([w, h], dtype=xy.dtype)) ** 2).sum(-1)  # in cells²
    t = torch.exp(-d2 / (2 * sigma**2))
    return t / t.sum(1, keepdim=True)


def fit_localiser(maps: torch.Tensor, xy: torch.Tensor, head: str = "linear", blocks: nn.Module | None = None,
                  epochs: int = 20, seed: int = 0, batch_size: int = 64) -> HeatmapLocaliser:
    """Train on (N, C, h, w) maps and (N, 2) normalised targets: cross-entropy to a Gaussian
    around the target cell plus the soft-argmax's L1 distance (which sub-cell precision needs)."""
    if len(maps) != len(xy) or len(maps) == 0:
        raise ProbeError(f"{len(maps)} maps and {len(xy)} targets: need the same, non-zero number")
    torch.manual_seed(seed)
    with torch.no_grad():
        probe = blocks(maps[:1]) if blocks is not None else maps[:1]
    model = HeatmapLocaliser(int(probe.shape[1]), head, blocks)
    h, w = probe.shape[-2:]
    if blocks is None:  # a frozen map: standardise its channels once
        model.mean.copy_(maps.mean((0, 2, 3), keepdim=True))
        model.std.copy_(maps.std((0, 2, 3), keepdim=True) + 1e-3)
    centres = cell_centres(h, w)
    opt = torch.optim.AdamW(model.parameters(), 3e-4 if blocks is not None else 1e-2, weight_decay=0.05)
    gen = torch.Generator().manual_seed(seed)
    model.train()
    for _ in range(epochs):
        for b in torch.randperm(len(maps), generator=gen).split(batch_size):
            logits, q = model(maps[b])
            loss = -(_soft_target(xy[b], centres, h, w) * logits.log_softmax(1)).sum(1).mean()
            loss = loss + 10.0 * (q - xy[b]).abs().sum(1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    return model.eval()


@torch.no_grad()
def locate(model: HeatmapLocaliser, maps: torch.Tensor, batch: int = 256) -> torch.Tensor:
    """(N, 2) soft-argmax positions, in batches."""
    return torch.cat([model(maps[s : s + batch])[1] for s in range(0, len(maps), batch)])


def scores(pred: np.ndarray | torch.Tensor, truth: np.ndarray | torch.Tensor, tolerance: float = 0.02) -> dict[str, float]:
    """Mean distance (normalised x/W, y/H) and the share within ``tolerance`` and twice it."""
    d = np.linalg.norm(np.asarray(pred, np.float64) - np.asarray(truth, np.float64), axis=-1)
    return {"mean": float(d.mean()), "within": float((d < tolerance).mean()),
            "within2": float((d < 2 * tolerance).mean()), "n": int(d.size)}
