"""Does a localiser trained on the human clips find the contact in the robot's view? (palmcast.probes.contact)

    .venv/bin/python scripts/contact_probe.py [--profile smoke] [--head linear|conv] [--finetune]

Reads the profile's latest clip, labels, features (for the backbone) and synthesize
truth under artifacts/latest/<profile>/. Trains a heatmap over the backbone's
stride-16 map on the training clips' first frames (hands inpainted as the features
stage does, plus ``--copies`` moved and zoomed copies each) to point at h_K
(``--row``, default 3: the contact). Then prints a Markdown table of the error (x/W,
y/H) and the share within 0.02, the precision opening needs. Rows: the localiser and a
constant (the training mean). Columns: the training images, the validation clips'
hand-free renders (moved the same way), and the robot's initial images of Tables 1–2
(``--robot-trials`` per cell), scored against the oracle's contact pixel.
``--finetune`` trains the backbone's last stride-16 blocks too. About 2 min on the
smoke study.
"""

from __future__ import annotations

import argparse
import copy
import csv
import sys
from pathlib import Path

import numpy as np
import torch
from torch import nn

from palmcast.data.clips import frame_paths
from palmcast.features import load_backbone
from palmcast.features.clip_tokens import clip_image
from palmcast.features.extract import preprocess
from palmcast.features.hand_removal import remove_hands
from palmcast.probes import contact as cp
from palmcast.report.tables import OPEN_TOLERANCE
from palmcast.trials.views import contact_views


def stride16(model: nn.Module, arch: str, finetune: bool) -> tuple[nn.Module, nn.Module | None]:
    """The backbone up to its stride-16 map, split into (frozen trunk, trainable copy of the last
    stride-16 blocks, or None)."""
    if arch == "mobilenet_v2":  # features.11..13: the 96-channel stride-16 stage
        cut = 11 if finetune else 14
        trunk, tail = model.features[:cut], model.features[cut:14]
    elif arch.startswith("resnet"):
        stem = [model.conv1, model.bn1, model.relu, model.maxpool, model.layer1, model.layer2]
        trunk = nn.Sequential(*(stem if finetune else [*stem, model.layer3]))
        tail = model.layer3
    else:
        raise cp.ProbeError(f"backbone arch {arch!r}: no stride-16 map wired; valid: mobilenet_v2, resnet18, resnet50")
    blocks = copy.deepcopy(tail).requires_grad_(True).train() if finetune else None
    return trunk.eval(), blocks


@torch.inference_mode()
def maps_of(trunk: nn.Module, images: list[np.ndarray], cfg) -> torch.Tensor:
    out = [trunk(preprocess(images[s : s + 32], cfg)).float() for s in range(0, len(images), 32)]
    return torch.cat(out).contiguous()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--root", default=".", help="the project root (holds artifacts/)")
    ap.add_argument("--row", type=int, default=3, help="which pose to locate, 1-based (3: the contact)")
    ap.add_argument("--head", default="linear", choices=cp.HEADS)
    ap.add_argument("--finetune", action="store_true", help="also train the backbone's last stride-16 blocks")
    ap.add_argument("--copies", type=int, default=12, help="moved and zoomed copies per training frame")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--robot-trials", type=int, default=10, help="robot scenes per Table 1–2 cell (0: none)")
    ap.add_argument("--hand-pad", type=float, default=0.25, help="as features.hand_pad (pipeline.yaml)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.manual_seed(args.seed)
    latest = Path(args.root) / "artifacts" / "latest" / args.profile
    clips_dir, labels, features = latest / "clip" / "clips", latest / "labels" / "labels", latest / "features" / "features"
    for p in (clips_dir, labels, features):
        if not p.is_dir():
            print(f"contact_probe: {p}: missing; run `palmcast run --profile {args.profile} --until features` first",
                  file=sys.stderr)
            return 2
    from palmcast.forecast.evaluation import hand_free_frames

    with open(labels / "clips.csv", newline="", encoding="utf-8") as f:
        clips = list(csv.DictReader(f))
    by_id = frame_paths(clips_dir)
    missing = [r["clip_id"] for r in clips if r["clip_id"] not in by_id]
    if missing:
        print(f"contact_probe: {labels / 'clips.csv'}: clips {missing[:3]} are not in {clips_dir / 'index.csv'}",
              file=sys.stderr)
        return 2
    frames = [by_id[r["clip_id"]] for r in clips]
    traj, valid = np.load(labels / "trajectories.npy"), np.load(labels / "valid.npy")
    row = args.row - 1
    if not 0 <= row < traj.shape[1]:
        print(f"contact_probe: --row {args.row}: the labels have rows 1..{traj.shape[1]}", file=sys.stderr)
        return 2
    hands_path = labels / "hand_boxes.npy"
    hands = np.load(hands_path) if hands_path.is_file() else None
    backbone = load_backbone(features / "backbone.json")
    try:
        trunk, blocks = stride16(backbone.model, backbone.config.arch, args.finetune)
    except cp.ProbeError as exc:
        print(f"contact_probe: {features / 'backbone.json'}: {exc}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    train_imgs, train_xy = [], []
    for i, r in enumerate(clips):
        if r.get("split") == "train" and valid[i, row]:
            img = clip_image(frames[i][0], r.get("mirrored") == "1")  # as the features stage sees it
            img = img if hands is None else remove_hands(img, hands[i, 0], args.hand_pad)
            got = cp.moved_copies(img, traj[i, row, :2], rng, args.copies)
            train_imgs += got[0]
            train_xy += got[1]
    if not train_imgs:
        print(f"contact_probe: {labels / 'clips.csv'}: no training clip with h_{args.row} labelled", file=sys.stderr)
        return 2
    xtr, ytr = maps_of(trunk, train_imgs, backbone.config), torch.tensor(np.array(train_xy), dtype=torch.float32)
    sets = {"training images": (xtr, ytr)}
    truth = latest / "synthesize" / "truth"
    val = [i for i, r in enumerate(clips) if r.get("split") in ("validation", "val") and valid[i, row]]
    free = hand_free_frames(truth, [clips[i] for i in val]) if truth.is_dir() else {}
    if free:
        vi, vy = [], []
        for j, path in sorted(free.items()):
            got = cp.moved_copies(clip_image(path, clips[val[j]].get("mirrored") == "1"), traj[val[j], row, :2],
                                  rng, 6)
            vi += got[0]
            vy += got[1]
        sets["validation hand-free renders, moved"] = (maps_of(trunk, vi, backbone.config), np.array(vy))
    if args.robot_trials > 0:
        views = list(contact_views(args.robot_trials, 0, {"width": 320, "height": 240}))  # the trials' own seeds
        imgs, contacts = [rgb for _, _, rgb, _ in views], np.array([h[0, :2] for _, _, _, h in views])
        sets["robot initial images (oracle contact)"] = (maps_of(trunk, imgs, backbone.config), contacts)
    model = cp.fit_localiser(xtr, ytr, args.head, blocks, args.epochs, args.seed)
    const = ytr.mean(0).numpy()
    what = f"{args.head} heatmap on the stride-16 map" + (" with its last blocks fine-tuned" if args.finetune else "")
    lines = [f"Locating h_{args.row} with a {what}; {len(train_imgs)} training images "
             f"({args.copies} moved copies per clip). Error in x/W, y/H; share within {OPEN_TOLERANCE} "
             "(what opening a handle needs).", "",
             "| predictor | " + " | ".join(sets) + " |", "|---|" + "---|" * len(sets)]
    for name, predict in (("localiser", lambda m: cp.locate(model, m).numpy()),
                          ("constant (training mean)", lambda m: np.repeat(const[None], len(m), 0))):
        cells = []
        for maps, y in sets.values():
            s = cp.scores(predict(maps), y, OPEN_TOLERANCE)
            cells.append(f"{s['mean']:.3f} ({100 * s['within']:.0f}%, n {s['n']})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
