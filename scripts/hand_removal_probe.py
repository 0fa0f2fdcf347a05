"""Where does the localisation chain break: the hand removal, or the backbone? (palmcast.probes.chain)

    .venv/bin/python scripts/hand_removal_probe.py [--profile smoke]

Reads the profile's latest features (world backbone), labels, clips, robot views and (smoke)
synthesize truth under artifacts/latest/<profile>/, and prints one Markdown table: for the
human first frames as the features stage hands them over (joint mask), with the padded box
mask, raw (the hand in view) and the smoke world's hand-free renders of the same frames (a
truth no real video has: the ceiling of any hand removal), the share of handle clips with a
predicted handle within 0.05 of the contact, and the 3-weight read-out's in-domain and
transfer gains (fitted on that variant's training clips).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from palmcast.features import load_backbone, read_rgb
from palmcast.features.clip_tokens import (
    clip_frames,
    clip_image,
    hand_boxes,
    hand_joints,
    mirrored_rows,
    read_csv,
)
from palmcast.features.hand_removal import remove_hands
from palmcast.forecast.evaluation import hand_free_frames
from palmcast.probes.chain import HANDLE_NOUNS, cell_centres, chain, part_maps
from palmcast.probes.chain_inputs import robot_side


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--root", default=".")
    ap.add_argument("--row", type=int, default=3)
    args = ap.parse_args(argv)
    latest = Path(args.root) / "artifacts" / "latest" / args.profile
    feats, labels = latest / "features" / "features", latest / "labels" / "labels"
    clips, views, truth = latest / "clip" / "clips", latest / "robot_views" / "views", latest / "synthesize" / "truth"
    for p in (feats, labels, clips, views, truth):
        if not p.is_dir():
            print(f"hand_removal_probe: {p} missing; run `palmcast run --profile {args.profile} chain` first",
                  file=sys.stderr)
            return 1
    backbone = load_backbone(feats / "backbone.json")
    rows = read_csv(labels / "clips.csv")
    ids, frames = clip_frames(clips, labels)
    flip = mirrored_rows(labels)
    boxes = hand_boxes(labels, len(ids))
    joints = hand_joints(labels, boxes)
    traj, valid = np.load(labels / "trajectories.npy"), np.load(labels / "valid.npy")
    free = hand_free_frames(truth, rows)
    keep = [i for i in range(len(ids)) if valid[i, args.row - 1] and i in free]
    variants = {
        "joint mask (the stage's)": lambda i, im: remove_hands(im, boxes[i, 0], 0.25, joints=joints[i, 0]),
        "padded box mask (before)": lambda i, im: remove_hands(im, boxes[i, 0], 0.25),
        "raw (hand in view)": lambda i, im: im,
        "hand-free render (truth)": None,
    }
    robot = robot_side(views, backbone)
    canvas = tuple(backbone.config.input_size)
    print(f"{len(keep)} clips with a labelled contact and a hand-free render; {len(robot['contacts'])} robot views\n")
    print("| first frames | handle within 0.05 (handle clips) | in-domain gain | transfer gain | read-out weights (handle, object, centre) |")
    print("|---|---|---|---|---|")
    for name, make in variants.items():
        images = []
        for i in keep:
            if make is None:
                im = read_rgb(free[i])
                images.append(np.ascontiguousarray(im[:, ::-1]) if flip[i] else im)
            else:
                images.append(make(i, clip_image(frames[i][0], bool(flip[i]))))
        maps = part_maps(backbone, images)
        centres = np.stack([cell_centres(canvas, maps.shape[2:], (int(rows[i]["width"]), int(rows[i]["height"])))
                            for i in keep])
        human = {"maps": maps, "centres": centres, "contacts": traj[keep, args.row - 1, :2].astype(np.float64),
                 "handle": np.array([rows[i]["noun"] in HANDLE_NOUNS for i in keep]),
                 "train": np.array([rows[i]["split"] == "train" for i in keep])}
        rec = chain(human, robot)
        w = rec["readout_weights"]
        print(f"| {name} | {100 * rec['hand_removal']['handle_within_radius']:.1f}% | "
              f"{rec['in_domain']['gain']:.2f}× | {rec['transfer']['gain']:.2f}× | "
              f"{w['handle']:.1f}, {w['object']:.1f}, {w['centre_distance']:.1f} |")
    readout_ceiling(robot, views, canvas)
    return 0


def readout_ceiling(robot: dict, views: Path, canvas: tuple[int, int]) -> None:
    """The read-out family's own limit: fitted and scored (5-fold) on the robot views, on the predicted
    part maps and on the true ones (from the segmentation render), handle objects and the rest apart."""
    import csv

    import cv2

    from palmcast.pretrain.corpus import fit_sample
    from palmcast.pretrain.labels import IGNORE, PARTS
    from palmcast.probes.chain import PartReadout, cell_features, mean_error

    with (views / "views.csv").open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    h, w = robot["maps"].shape[2:]
    truth = np.zeros_like(robot["maps"])
    for k, r in enumerate(rows):
        pa = cv2.imread(str(views / r["parts"]), cv2.IMREAD_UNCHANGED)
        _, _, fitted, _ = fit_sample(np.zeros((*pa.shape, 3), np.uint8), pa, pa, np.zeros(pa.shape, np.float32), canvas)
        cells = fitted[4::8, 4::8][:h, :w]
        for c in range(len(PARTS)):
            truth[k, c] = (cells == c) & (cells != IGNORE)
    folds = np.array_split(np.random.default_rng(0).permutation(len(rows)), 5)
    print("\n| robot views, read-out fitted on robot views (5-fold) | all | handle objects | bowl, veggies | constant (all) |")
    print("|---|---|---|---|---|")
    for name, maps in (("predicted part maps", robot["maps"]), ("true part maps", truth)):
        feats = cell_features(maps, robot["centres"])
        pred = np.zeros_like(robot["contacts"])
        for f in folds:
            tr = np.setdiff1d(np.arange(len(rows)), f)
            pred[f] = PartReadout().fit(feats[tr], robot["centres"][tr], robot["contacts"][tr]).predict(
                feats[f], robot["centres"][f])
        hnd = robot["handle"]
        const = mean_error(np.broadcast_to(robot["contacts"].mean(0), robot["contacts"].shape), robot["contacts"])
        print(f"| {name} | {mean_error(pred, robot['contacts']):.3f} | {mean_error(pred[hnd], robot['contacts'][hnd]):.3f} | "
              f"{mean_error(pred[~hnd], robot['contacts'][~hnd]):.3f} | {const:.3f} |")


if __name__ == "__main__":
    raise SystemExit(main())
