"""The pretraining corpus: randomised renders of this world's scenes with free dense labels.

Each scene is one of the smoke world's kitchens (`palmcast.world.kitchen.sample_layout`),
often with its look drawn from a much wider range (``vary_appearance``) and often thinned to a
few objects placed freely (``thin_layout``: a plain table with one to three objects), every
articulated part at a random state, and with probability ``hand`` the human hand posed at
random near an object as an occluder. Each scene is seen from ``views`` cameras at random:
0.5-2 m from a point on an object or the counter, any yaw across the front half, any height,
fovy 35-70 deg, 4:3 or 16:9. Labels (`palmcast.pretrain.labels`): object kind and part per
pixel from MuJoCo's segmentation render, and metric depth from the same pass as the colour.

Never a robot scene, never the Panda: only the kitchen builder is imported. Seeds: scene ``i``
draws from ``default_rng([seed, i, CORPUS_TAG])``; ``seed`` must lie at or above ``MIN_SEED``,
far from every seed `synthesize` (``[seed, index, 17 | 29]``) and the trials use
(tests/pretrain/test_labels_and_corpus.py checks both).

Images are fitted into the backbone's input canvas exactly as the features stage fits frames
(`palmcast.features.extract.fit_image`, ``pad``); label padding is ``IGNORE``.
Output: ``images.npy`` (N, H, W, 3) uint8, ``kinds.npy`` / ``parts.npy`` (N, H, W) uint8,
``depth.npy`` (N, H, W) float16 (0 on padding), ``scenes.csv`` (scene, view, seed, camera).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import cv2
import mujoco
import numpy as np

from palmcast.errors import PalmcastError
from palmcast.features.extract import IMAGENET_MEAN, fit_image
from palmcast.pretrain.labels import IGNORE, geom_tables, segment
from palmcast.synth.cameras import look_at, mujoco_quat
from palmcast.world.human_hand import GRIPS, HAND_GEOM_GROUP, HandPoser
from palmcast.world.kitchen import (
    VIEW_CAMERA,
    build_kitchen,
    render_flags,
    sample_layout,
    thin_layout,
    vary_appearance,
)
from palmcast.world.rendering import linear_depth, make_renderer

CORPUS_TAG = 4111  # the third entropy word of every corpus scene: synthesize uses 17 and 29
MIN_SEED = 1_000_000  # synthesize's seeds are small ints; the trials' are digests never drawn here
ASPECTS = ((224, 168), (256, 144))  # 4:3 and 16:9 render sizes (W, H)


class CorpusError(PalmcastError, ValueError):
    """A corpus parameter that cannot be used; the message names it."""


@dataclass(frozen=True)
class CorpusParams:
    """``corpus.*``: scene count, views per scene, base seed, the canvas (H, W), and the odds of each variation."""

    scenes: int = 150
    views: int = 4
    seed: int = 1_000_003
    canvas: tuple[int, int] = (160, 224)
    varied: float = 0.6  # vary_appearance
    thin: float = 0.5  # thin_layout: one to three objects, placed freely
    hand: float = 0.4  # the hand as an occluder
    shards: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.scenes, int) or self.scenes < 1 or not isinstance(self.views, int) or self.views < 1:
            raise CorpusError(f"corpus.scenes={self.scenes!r}, corpus.views={self.views!r}: must be ints >= 1")
        if not isinstance(self.seed, int) or self.seed < MIN_SEED:
            raise CorpusError(f"corpus.seed={self.seed!r}: must be an int >= {MIN_SEED} "
                              "(disjoint from synthesize's and the trials' seeds)")
        if len(self.canvas) != 2 or min(self.canvas) < 32:
            raise CorpusError(f"corpus.canvas={self.canvas!r}: give [H, W], each >= 32")
        for name in ("varied", "thin", "hand"):
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                raise CorpusError(f"corpus.{name}={getattr(self, name)!r}: must be a probability in [0, 1]")

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> CorpusParams:
        known = {f.name for f in fields(cls)}
        bad = sorted(set(params) - known)
        if bad:
            raise CorpusError(f"corpus.{bad[0]}: unknown parameter; valid: {', '.join(sorted(known))}")
        p = dict(params)
        if "canvas" in p:
            p["canvas"] = tuple(int(v) for v in p["canvas"])
        return cls(**p)


def scene_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of corpus scene ``index``."""
    return np.random.default_rng([seed, index, CORPUS_TAG])


def _random_states(kit: Any, data: mujoco.MjData, rng: np.random.Generator) -> None:
    for info in kit.objects.values():
        for role, (lo, hi) in info.joint_ranges.items():
            jid = mujoco.mj_name2id(kit.model, mujoco.mjtObj.mjOBJ_JOINT, info.joints[role])
            data.qpos[kit.model.jnt_qposadr[jid]] = float(rng.uniform(lo, hi)) if rng.random() < 0.5 else lo


def _targets(kit: Any, data: mujoco.MjData) -> list[np.ndarray]:
    """Points worth looking at: each object's sites (handles, centres) and its placement."""
    pts = []
    for info in kit.objects.values():
        for name in info.sites.values():
            pts.append(data.site_xpos[mujoco.mj_name2id(kit.model, mujoco.mjtObj.mjOBJ_SITE, name)].copy())
        pl = info.placement
        pts.append(np.array([pl.x, pl.y, pl.z + 0.1]))
    return pts


def _pose_hand(kit: Any, data: mujoco.MjData, target: np.ndarray, rng: np.random.Generator) -> None:
    poser = HandPoser(kit.model, kit.hand)
    axis = rng.normal(size=3)
    angle = float(rng.uniform(0, np.pi))
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis / np.linalg.norm(axis)]))
    pos = target + rng.uniform([-0.15, -0.25, -0.05], [0.15, -0.03, 0.2])
    poser.set_pose(data, pos, rot.reshape(3, 3), GRIPS[str(rng.choice(sorted(GRIPS)))])


def _camera(target: np.ndarray, counter_h: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A camera centre 0.5-2 m from ``target``, any yaw over the front half, 5-65 deg above it."""
    dist = float(rng.uniform(0.5, 2.0))
    yaw = float(rng.uniform(-1.45, 1.45))  # off the objects' front (-y)
    elev = float(np.deg2rad(rng.uniform(5, 65)))
    offset = dist * np.array([np.sin(yaw) * np.cos(elev), -np.cos(yaw) * np.cos(elev), np.sin(elev)])
    centre = target + offset
    centre[2] = max(centre[2], counter_h + 0.05)
    aim = target + rng.normal(0, 0.06, 3)
    return centre, aim


def render_scene(p: CorpusParams, index: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]]:
    """Scene ``index``'s views: (image, kinds, parts, depth, record) each, fitted into the canvas."""
    rng = scene_rng(p.seed, index)
    layout = sample_layout(rng)
    if rng.random() < p.varied:
        layout = vary_appearance(layout, rng)
    if rng.random() < p.thin:
        kinds = list(layout.placements)
        layout = thin_layout(layout, {kinds[int(rng.integers(len(kinds)))]}, rng, keep=float(rng.uniform(0.0, 0.4)))
    kit = build_kitchen(layout, "right" if rng.random() < 0.75 else "left")
    m, data = kit.model, kit.new_data()
    _random_states(kit, data, rng)
    mujoco.mj_kinematics(m, data)
    targets = _targets(kit, data)
    show_hand = bool(rng.random() < p.hand)
    if show_hand:
        _pose_hand(kit, data, targets[int(rng.integers(len(targets)))], rng)
    mujoco.mj_kinematics(m, data)
    tables = geom_tables(m)
    opt = mujoco.MjvOption()
    opt.geomgroup[HAND_GEOM_GROUP] = int(show_hand)
    out, renderers = [], {}
    for v in range(p.views):
        w, h = ASPECTS[int(rng.integers(len(ASPECTS)))]
        fovy = float(rng.uniform(35, 70))
        centre, aim = _camera(targets[int(rng.integers(len(targets)))], layout.counter_height, rng)
        pose = look_at(centre, aim, float(rng.uniform(-0.15, 0.15)))
        m.cam_pos[kit.camera_id], m.cam_quat[kit.camera_id], m.cam_fovy[kit.camera_id] = centre, mujoco_quat(pose), fovy
        mujoco.mj_kinematics(m, data)
        mujoco.mj_camlight(m, data)  # cameras move in mj_camlight, not in mj_kinematics
        r = renderers.get((w, h)) or renderers.setdefault((w, h), make_renderer(m, h, w))
        r.update_scene(data, camera=VIEW_CAMERA, scene_option=opt)
        render_flags(r.scene)
        rgb = np.empty((h, w, 3), np.uint8)
        raw = np.empty((h, w), np.float32)
        r.render()  # makes the context current and draws the scene
        mujoco.mjr_readPixels(rgb, raw, r._rect, r._mjr_context)  # noqa: SLF001 (one pass: colour and depth)
        rgb, depth = np.flipud(rgb).copy(), linear_depth(r, np.flipud(raw).copy())
        kinds, parts = segment(r, tables)
        out.append((*fit_sample(rgb, kinds, parts, depth, p.canvas),
                    {"scene": index, "view": v, "width": w, "height": h, "fovy": round(fovy, 3),
                     "hand": int(show_hand), "camera": " ".join(f"{c:.4f}" for c in centre)}))
    for r in renderers.values():
        r.close()
    return out


def fit_sample(rgb: np.ndarray, kinds: np.ndarray, parts: np.ndarray, depth: np.ndarray,
               canvas: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """An image and its labels fitted into ``canvas`` (H, W) as the features stage fits frames (pad)."""
    image = fit_image(rgb, canvas, "pad", IMAGENET_MEAN)
    ch, cw = canvas
    ih, iw = rgb.shape[:2]
    s = min(ch / ih, cw / iw)
    nh, nw = max(1, round(ih * s)), max(1, round(iw * s))
    top, left = (ch - nh) // 2, (cw - nw) // 2

    def place(a: np.ndarray, fill: float, dtype: Any) -> np.ndarray:
        o = np.full(canvas, fill, dtype)
        o[top : top + nh, left : left + nw] = cv2.resize(a, (nw, nh), interpolation=cv2.INTER_NEAREST)
        return o

    return image, place(kinds, IGNORE, np.uint8), place(parts, IGNORE, np.uint8), \
        place(depth.astype(np.float32), 0.0, np.float32).astype(np.float16)


def render_corpus(p: CorpusParams, indices: list[int], out: Path,
                  progress: Callable[[Iterable[int]], Iterable[int]] = lambda it: it) -> dict[str, Any]:
    """Render scenes ``indices`` into ``out``; returns the stage's metrics."""
    images, kinds, parts, depth, rows = [], [], [], [], []
    for i in progress(indices):
        for img, k, pa, d, rec in render_scene(p, i):
            images.append(img)
            kinds.append(k)
            parts.append(pa)
            depth.append(d)
            rows.append(rec)
    write_corpus(out, np.stack(images), np.stack(kinds), np.stack(parts), np.stack(depth), rows)
    return corpus_metrics(np.stack(parts), rows)


def write_corpus(out: Path, images, kinds, parts, depth, rows: list[dict]) -> None:  # noqa: ANN001
    out.mkdir(parents=True, exist_ok=True)
    for name, a in (("images", images), ("kinds", kinds), ("parts", parts), ("depth", depth)):
        np.save(out / f"{name}.npy", a)
    with (out / "scenes.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def read_corpus(path: Path) -> dict[str, np.ndarray]:
    """A corpus directory's arrays (memory-mapped) by name."""
    try:
        return {n: np.load(path / f"{n}.npy", mmap_mode="r", allow_pickle=False)
                for n in ("images", "kinds", "parts", "depth")}
    except (OSError, ValueError) as exc:
        raise CorpusError(f"{path}: not a corpus directory ({exc})") from exc


def merge_corpus(parts_dirs: list[Path], out: Path) -> dict[str, Any]:
    """Concatenate the shards' corpora in shard order (each shard holds a contiguous scene range)."""
    arrays = [read_corpus(p) for p in parts_dirs]
    rows = []
    for p in parts_dirs:
        with (p / "scenes.csv").open(newline="", encoding="utf-8") as f:
            rows += list(csv.DictReader(f))
    order = np.argsort([int(r["scene"]) * 1000 + int(r["view"]) for r in rows], kind="stable")
    cat = {n: np.concatenate([a[n] for a in arrays])[order] for n in arrays[0]}
    write_corpus(out, cat["images"], cat["kinds"], cat["parts"], cat["depth"], [rows[i] for i in order])
    return corpus_metrics(cat["parts"], [rows[i] for i in order])


def corpus_metrics(parts: np.ndarray, rows: list[dict]) -> dict[str, Any]:
    valid = parts != IGNORE
    return {"images": len(rows), "scenes": len({int(r["scene"]) for r in rows}),
            "with_hand": sum(int(r["hand"]) for r in rows),
            "handle_pixel_fraction": round(float(((parts == 1) & valid).sum() / max(1, valid.sum())), 5)}
