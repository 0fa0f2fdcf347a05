"""The localisation chain: from the world backbone's part maps to the contact in the robot's view, link by link.

Every learned result needs a model, trained on human clips, that finds the contact in the robot's
view. This probe measures the links of that chain with the frozen world backbone
(`palmcast.features.world_net`), each as one number:

1. pretext (stage pretrain's card): part IoU on held-out renders and on the robot's trial views;
2. **hand removal**: in the handle clips' first frames *as the features stage hands them over*
   (mirrored, hands masked), the share in which a predicted handle (part probability > 0.5 at
   stride 8) lies within ``radius`` (0.05) of the labelled contact;
3. **in-domain**: a 3-parameter read-out fitted on the training clips, scored on the validation
   clips, against the constant (the training contacts' mean);
4. **transfer**: the same read-out scored on the robot's trial views against the strictest constant
   (the robot contacts' own mean), as the localisation gate scores its ridge.

Links 3 and 4 are also measured **told the object**: the same read-out whose cells score only the
clip's own object kind (from its EPIC noun; on the robot's views from the trial's task), as a goal
image or the task's noun tells a policy. The gap between the two says how much of the error is the
scene's ambiguity (which of its objects the hand goes to), not the backbone's.

The read-out is a soft-argmax over the stride-8 cells of the image: each cell scores
``a·handle + b·object + c·distance to the centre`` (handle: the handle part's probability; object:
any object part; told the object, both times the probability that the cell shows that kind), the
contact is the score-weighted mean of the cells' centres. Three numbers, fitted by gradient descent
on mean distance; with so few, a cue the human clips teach can only be one the robot's views also
show. The toaster's dials (part ``knob``) are not handles here: no task acts on a dial, and
counting them put the toaster's forecast on its dials. Cell centres are in the original image's
normalised coordinates (the canvas's letterbox padding is no cell).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from palmcast.features.extract import Backbone, preprocess
from palmcast.features.world_net import WorldNet
from palmcast.pretrain.labels import BODY, HANDLE, KNOB, LID

HANDLE_NOUNS = ("drawer", "cupboard", "oven")  # EPIC noun keys of the objects opened by a handle
HANDLE_KINDS = ("drawers", "door", "toaster")


@torch.inference_mode()
def dense_maps(backbone: Backbone, images: Sequence[np.ndarray], kinds: Sequence[int] | None = None,
               batch: int = 32) -> tuple[np.ndarray, np.ndarray | None]:
    """Stride-8 part probabilities (N, parts, h, w) float32 of RGB images, preprocessed as the features
    stage does, and with ``kinds`` (a kind id per image) the probability (N, h, w) of that kind."""
    if not isinstance(backbone.model, WorldNet):
        raise TypeError("part maps need the world backbone (features.backbone: world)")
    parts_out, kind_out = [], []
    for i in range(0, len(images), batch):
        x = preprocess(list(images[i : i + batch]), backbone.config).to(backbone.device)
        kind_logits, parts, _ = backbone.model(x)
        parts_out.append(parts.softmax(1).float().cpu().numpy())
        if kinds is not None:
            k = torch.as_tensor(np.asarray(kinds[i : i + batch]), dtype=torch.long)
            p = kind_logits.softmax(1).float().cpu()
            kind_out.append(p[torch.arange(len(k)), k].numpy())
    return np.concatenate(parts_out), (np.concatenate(kind_out) if kinds is not None else None)


def part_maps(backbone: Backbone, images: Sequence[np.ndarray], batch: int = 32) -> np.ndarray:
    """Stride-8 part probabilities (N, parts, h, w) float32 (:func:`dense_maps` without kinds)."""
    return dense_maps(backbone, images, batch=batch)[0]


def cell_centres(canvas: tuple[int, int], grid: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """(h*w, 2) centre of each grid cell in the (W, H) = ``size`` image's normalised coordinates, NaN on padding."""
    ch, cw = canvas
    iw, ih = size
    s = min(ch / ih, cw / iw)
    nh, nw = max(1, round(ih * s)), max(1, round(iw * s))
    top, left = (ch - nh) // 2, (cw - nw) // 2
    gh, gw = grid
    ys, xs = (np.arange(gh) + 0.5) * ch / gh, (np.arange(gw) + 0.5) * cw / gw
    u, v = (xs - left) / nw, (ys - top) / nh
    uu, vv = np.meshgrid(u, v)
    pts = np.stack([uu.ravel(), vv.ravel()], 1)
    pts[(pts < 0).any(1) | (pts > 1).any(1)] = np.nan
    return pts


def cell_features(maps: np.ndarray, centres: np.ndarray, kind: np.ndarray | None = None) -> np.ndarray:
    """(N, h*w, 3): handle probability, object probability, distance to the image centre; with ``kind``
    (N, h, w), the probability that a cell shows the object the read-out is told of, the first two
    are that object's handle and that object."""
    flat = maps.reshape(len(maps), maps.shape[1], -1)
    handle = flat[:, HANDLE]
    obj = flat[:, HANDLE] + flat[:, KNOB] + flat[:, LID] + flat[:, BODY]
    if kind is not None:
        k = kind.reshape(len(kind), -1)
        handle, obj = handle * k, k
    dist = np.broadcast_to(np.nan_to_num(np.linalg.norm(centres - 0.5, axis=-1), nan=1.0), handle.shape)
    return np.stack([handle, obj, dist], -1)  # padding cells: finite values, masked by their NaN centre


def handle_hits(maps: np.ndarray, centres: np.ndarray, contacts: np.ndarray, radius: float = 0.05) -> np.ndarray:
    """(N,) bool: a predicted handle cell (probability > 0.5) within ``radius`` of each contact."""
    flat = maps.reshape(len(maps), maps.shape[1], -1)
    is_handle = flat[:, HANDLE] > 0.5
    d = np.linalg.norm(centres - contacts[:, None, :], axis=-1)  # (N, h*w), NaN on padding
    return np.any(is_handle & (np.nan_to_num(d, nan=np.inf) <= radius), axis=1)


class PartReadout:
    """Soft-argmax over cells with a 3-weight linear score (see the module docstring)."""

    def __init__(self, steps: int = 300, lr: float = 0.05, seed: int = 0):
        self.steps, self.lr, self.seed = steps, lr, seed
        self.w = np.zeros(3)

    @staticmethod
    def _predict(w: torch.Tensor, f: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        score = (f * w).sum(-1).masked_fill(torch.isnan(c[..., 0]), -1e9)
        return (score.softmax(-1)[..., None] * torch.nan_to_num(c)).sum(-2)

    def fit(self, feats: np.ndarray, centres: np.ndarray, contacts: np.ndarray) -> PartReadout:
        torch.manual_seed(self.seed)
        f, c = torch.as_tensor(feats, dtype=torch.float64), torch.as_tensor(centres, dtype=torch.float64)
        y = torch.as_tensor(contacts, dtype=torch.float64)
        w = torch.zeros(3, dtype=torch.float64, requires_grad=True)
        opt = torch.optim.Adam([w], lr=self.lr)
        for _ in range(self.steps):
            loss = (self._predict(w * 10, f, c) - y).norm(dim=-1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        self.w = w.detach().numpy() * 10
        return self

    def predict(self, feats: np.ndarray, centres: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self._predict(torch.as_tensor(self.w), torch.as_tensor(feats, dtype=torch.float64),
                                 torch.as_tensor(centres, dtype=torch.float64)).numpy()


def mean_error(pred: np.ndarray, truth: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(pred) - np.asarray(truth), axis=1).mean())


def _gain(constant: float, error: float) -> float:
    return constant / error if error > 0 else float("inf")


def _readout_links(human: dict[str, np.ndarray], robot: dict[str, np.ndarray], told: bool) -> dict[str, Any]:
    """Links 3 and 4 with one read-out: fitted on the human training clips, scored on the validation
    clips and on the robot's views; ``told``: the cells score the clip's own object kind only."""
    fh = cell_features(human["maps"], human["centres"], human["kind"] if told else None)
    fr = cell_features(robot["maps"], robot["centres"], robot["kind"] if told else None)
    tr, va = human["train"], ~human["train"]
    readout = PartReadout().fit(fh[tr], human["centres"][tr], human["contacts"][tr])
    in_err = mean_error(readout.predict(fh[va], human["centres"][va]), human["contacts"][va])
    in_const = mean_error(np.broadcast_to(human["contacts"][tr].mean(0), human["contacts"][va].shape),
                          human["contacts"][va])
    rob_pred = readout.predict(fr, robot["centres"])
    rob_err = mean_error(rob_pred, robot["contacts"])
    rob_const = mean_error(np.broadcast_to(robot["contacts"].mean(0), robot["contacts"].shape), robot["contacts"])
    rh = robot["handle"]
    ceiling = PartReadout().fit(fr, robot["centres"], robot["contacts"])
    return {
        "readout_weights": {"handle": float(readout.w[0]), "object": float(readout.w[1]),
                            "centre_distance": float(readout.w[2])},
        "in_domain": {"train_clips": int(tr.sum()), "validation_clips": int(va.sum()), "error": in_err,
                      "constant": in_const, "gain": _gain(in_const, in_err)},
        "transfer": {"robot_views": int(len(robot["contacts"])), "error": rob_err, "constant": rob_const,
                     "gain": _gain(rob_const, rob_err),
                     "handle_views_error": mean_error(rob_pred[rh], robot["contacts"][rh]) if rh.any() else None,
                     "robot_fitted_error": mean_error(ceiling.predict(fr, robot["centres"]), robot["contacts"])},
    }


def chain(human: dict[str, np.ndarray], robot: dict[str, np.ndarray], radius: float = 0.05) -> dict[str, Any]:
    """Links 2-4 from the human first frames' and robot views' maps (each: maps, centres, contacts, handle,
    optionally ``kind`` (N, h, w), the probability of its own object kind, and for the human clips
    ``train``, a bool split). With ``kind`` on both sides, links 3 and 4 told the object as well."""
    hits = handle_hits(human["maps"], human["centres"], human["contacts"], radius)
    rob_hits = handle_hits(robot["maps"], robot["centres"], robot["contacts"], radius)
    rh = robot["handle"]
    rec = {
        "radius": radius,
        "hand_removal": {"handle_clips": int(human["handle"].sum()),
                         "handle_within_radius": float(hits[human["handle"]].mean()) if human["handle"].any() else None,
                         "robot_handle_views": int(rh.sum()),
                         "robot_handle_within_radius": float(rob_hits[rh].mean()) if rh.any() else None},
        **_readout_links(human, robot, told=False),
    }
    if human.get("kind") is not None and robot.get("kind") is not None:
        rec["told_object"] = _readout_links(human, robot, told=True)
    return rec
