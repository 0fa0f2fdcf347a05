"""The pretrained backbone's card: pretext scores on held-out renders and on the robot's views, and a figure.

The robot's trial views (stage ``robot_views``, never trained on) carry part maps from the
segmentation render; here they are fitted into the same canvas and scored like the held-out
renders. The figure shows, per row, an image, its true parts and the predicted ones.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from palmcast.features.world_net import WorldNet
from palmcast.pretrain.corpus import fit_sample
from palmcast.pretrain.fit import dense_scores, predict
from palmcast.pretrain.labels import IGNORE, PARTS

# one colour per part id (background, handle, knob, lid, body, surface); padding is black
PART_COLOURS = np.array([[40, 40, 40], [255, 40, 40], [255, 200, 0], [60, 140, 255], [150, 150, 150],
                         [90, 200, 90]], np.uint8)


def robot_view_samples(views_dir: Path, canvas: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The robot views' images, kinds (unknown: IGNORE) and parts fitted into ``canvas``."""
    images, kinds, parts = [], [], []
    with (views_dir / "views.csv").open(newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            rgb = cv2.cvtColor(cv2.imread(str(views_dir / row["image"])), cv2.COLOR_BGR2RGB)
            pa = cv2.imread(str(views_dir / row["parts"]), cv2.IMREAD_UNCHANGED)
            img, _, p, _ = fit_sample(rgb, np.full(pa.shape, IGNORE, np.uint8), pa,
                                      np.zeros(pa.shape, np.float32), canvas)
            images.append(img)
            parts.append(p)
            kinds.append(np.full(p.shape, IGNORE, np.uint8))
    return np.stack(images), np.stack(kinds), np.stack(parts)


def robot_scores(model: WorldNet, views_dir: Path, canvas: tuple[int, int]) -> dict[str, Any]:
    images, kinds, parts = robot_view_samples(views_dir, canvas)
    scores = dense_scores(model, images, kinds, parts)
    scores.pop("kind_iou")
    scores.pop("mean_kind_iou")
    return scores


def colour_parts(parts: np.ndarray) -> np.ndarray:
    out = np.zeros((*parts.shape, 3), np.uint8)
    known = parts != IGNORE
    out[known] = PART_COLOURS[np.minimum(parts[known], len(PART_COLOURS) - 1)]
    return out


def parts_figure(model: WorldNet, images: np.ndarray, parts: np.ndarray, path: Path) -> None:
    """Rows of (image, true parts, predicted parts), upsampled from stride 8 to the canvas."""
    _, prob = predict(model, images)
    pred = prob.argmax(1).astype(np.uint8)
    h, w = images.shape[1:3]
    rows = []
    for img, truth, p in zip(images, parts, pred, strict=True):
        up = cv2.resize(p, (w, h), interpolation=cv2.INTER_NEAREST)
        rows.append(np.concatenate([img, colour_parts(truth), colour_parts(up)], 1))
    sheet = np.concatenate(rows, 0)
    legend = " ".join(f"{n}" for n in PARTS)
    sheet = np.concatenate([np.full((18, sheet.shape[1], 3), 255, np.uint8), sheet], 0)
    cv2.putText(sheet, f"image | true parts | predicted ({legend})", (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                (0, 0, 0), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
        raise OSError(f"{path}: cannot write the parts figure")


def card_markdown(card: dict[str, Any]) -> str:
    """The card as a Markdown table of the pretext scores."""
    h, r = card["pretext"]["heldout"], card["pretext"].get("robot_views", {})
    lines = ["# The world backbone", "",
             f"Corpus: {card['corpus']['images']} renders of {card['corpus']['scenes']} scenes "
             f"({card['corpus']['with_hand']} with a hand); trained on {card['pretext']['train_images']}, "
             f"held out {card['pretext']['heldout_images']} (whole scenes). Init: {card['params']['init']}, "
             f"{card['params']['epochs']} epochs.", "",
             "| part IoU | held-out renders | robot trial views (never trained on) |", "|---|---|---|"]
    for name in PARTS[1:]:
        fmt = lambda v: "–" if v is None else f"{v:.2f}"  # noqa: E731
        lines.append(f"| {name} | {fmt(h['part_iou'][name])} | {fmt(r.get('part_iou', {}).get(name))} |")
    lines.append(f"| **mean part IoU** | {h['mean_part_iou']:.2f} | "
                 f"{r['mean_part_iou']:.2f} |" if r else f"| **mean part IoU** | {h['mean_part_iou']:.2f} | – |")
    lines += ["", f"Mean object-kind IoU on held-out renders: {h['mean_kind_iou']:.2f}.", ""]
    return "\n".join(lines)
