"""Can frozen image tokens locate where an interaction starts? A linear probe against the position prior.

The model must infer h_1 from an image with no hand in it. Before blaming the model,
ask the features: train (a) a *position prior*, one learned logit per grid cell that
ignores the image, and (b) a *linear probe*, a shared linear score per token plus that
prior, to classify which cell h_1 lies in, and compare their cross-entropy on the
validation clips. If the probe is no better than the prior, the tokens do not carry
the start location in a form a small model can read off from this much data, and
no head on top of them will deploy well. ``scripts/start_probe.py`` runs it on a
study's artifacts (with synthesize's hand-free renders when there are any).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class ProbeResult:
    val_ce: float  # mean cross-entropy of the labelled start cell on the validation clips (nats)
    val_accuracy: float  # top-1: the highest-scoring cell is the labelled one
    train_ce: float

    def row(self) -> str:
        return f"{self.val_ce:.3f} | {self.val_accuracy:.3f} | {self.train_ce:.3f}"


def start_cells(xy: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    """Normalised (x, y) (N, 2) -> row-major cell index in a rows x cols grid, clamped to the image."""
    rows, cols = grid
    c = np.clip(np.floor(xy[:, 0] * cols), 0, cols - 1)
    r = np.clip(np.floor(xy[:, 1] * rows), 0, rows - 1)
    return (r * cols + c).astype(np.int64)


def fit_probe(
    train_tokens: np.ndarray | None, train_cells: np.ndarray, val_tokens: np.ndarray | None, val_cells: np.ndarray,
    num_cells: int, weight_decay: float = 0.1, steps: int = 300, seed: int = 0,
) -> ProbeResult:
    """Fit the per-cell prior (tokens None) or prior + shared linear token score; tokens (N, L, C)."""
    torch.manual_seed(seed)
    bias = torch.zeros(num_cells, requires_grad=True)
    params = [bias]
    ytr, yva = torch.as_tensor(train_cells), torch.as_tensor(val_cells)
    xtr = xva = None
    if train_tokens is not None:
        tr = torch.as_tensor(np.asarray(train_tokens, np.float32))
        mean = tr.reshape(-1, tr.shape[-1]).mean(0)
        std = tr.reshape(-1, tr.shape[-1]).std(0) + 1e-3
        xtr = (tr - mean) / std
        xva = (torch.as_tensor(np.asarray(val_tokens, np.float32)) - mean) / std
        w = torch.zeros(tr.shape[-1], requires_grad=True)
        params.append(w)
    opt = torch.optim.Adam(params, lr=1e-2, weight_decay=weight_decay if xtr is not None else 0.0)

    def logits(x: torch.Tensor | None, n: int) -> torch.Tensor:
        return bias.expand(n, -1) if x is None else x @ params[1] + bias

    for _ in range(steps):
        loss = F.cross_entropy(logits(xtr, len(ytr)), ytr)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        lv = logits(xva, len(yva))
        return ProbeResult(float(F.cross_entropy(lv, yva)), float((lv.argmax(1) == yva).float().mean()),
                           float(F.cross_entropy(logits(xtr, len(ytr)), ytr)))
