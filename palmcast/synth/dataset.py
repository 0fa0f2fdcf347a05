"""The whole smoke-world dataset: plan every video from the seed, record a shard of them, merge the shards.

:func:`plan_dataset` is pure and cheap (no rendering): from :class:`SynthParams`
it draws, per video, the participant and video id, the split (by video), the
camera (egocentric, or third-person for ``third_person_fraction`` of the
videos), the hand side, FrankMocap's frame naming (``video`` and ``epic``,
half each, shuffled, so readers must handle both), the fps (cycled from
``fps``, shuffled), the kitchen layout, the initial
object states and a task list. Tasks are dealt from a pool holding
``clips_per_task`` of each task, only where feasible (open only what is closed),
so every task gets its clips. Every shard computes the same plan and records
``shard.take(plan)``; :func:`merge_shards` joins their outputs.

Output layout (docs/interfaces.md): ``epic/<Pxx>/videos/<Pxx_yy>.MP4``;
``annotations/EPIC_100_{train,validation,video_info}.csv``;
``hands/<video_id>/mocap/<frame>_prediction_result.pkl``; ``truth/`` (see
``palmcast.synth.truth``); ``sheets/<task>.png``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from palmcast.synth import cameras as cm
from palmcast.synth import epic
from palmcast.synth.errors import SynthError
from palmcast.synth.frankmocap import MocapNoise
from palmcast.synth.record import RecordSettings, frame_times, record_video
from palmcast.synth.timeline import build_timeline
from palmcast.synth.vocabulary import TASK_IDS, task
from palmcast.world import kitchen as kt

__all__ = ["SynthParams", "VideoPlan", "merge_shards", "plan_dataset", "record_shard"]


VIEWPOINTS = ("robot_range", "ego_locked")
FREE_MOTIONS = ("all_directions", "sideways")
APPEARANCES = ("kitchen", "varied")
COMPOSITIONS = ("full", "varied", "single")


@dataclass(frozen=True)
class SynthParams:
    """Parameters of the ``synthesize`` stage (``from_params`` names any unknown key)."""

    seed: int = 0
    clips_per_task: int = 20
    actions_per_video: tuple[int, int] = (4, 6)
    fps: tuple[float, ...] = (10.0,)
    width: int = 456
    height: int = 256
    # [[W, H], ...] cycled over videos (shuffled) like fps; empty: every video is width x height
    frame_sizes: tuple[tuple[int, int], ...] = ()
    # robot_range: heads span the robot camera's viewpoints, gaze decoupled from the contact;
    # ego_locked: the former world (gaze on the contact, robot viewpoints excluded), an ablation
    viewpoints: str = "robot_range"
    # all_directions: the bowl and the veggies move any way on the counter; sideways: mostly ±x (former)
    free_motion: str = "all_directions"
    # kitchen: the counters, walls and finishes of sample_layout; varied: any colours, open-plan
    # kitchens, any lights (kitchen.vary_appearance), the look drawn as widely as real kitchens differ
    appearance: str = "kitchen"
    # full: every kitchen holds all five objects in their slots; varied: the acted objects and each
    # other one with probability 0.3, moved along the counter (kitchen.thin_layout), often one alone
    composition: str = "full"
    participants: int = 4
    validation_fraction: float = 0.2
    third_person_fraction: float = 0.15
    left_hand_fraction: float = 0.25
    gap_seconds: tuple[float, float] = (0.7, 1.6)
    pickle_margin: int = 2
    min_visible: float = 0.5
    noise: MocapNoise = field(default_factory=MocapNoise)
    shards: int = 2  # how many shards the stage runs in (read by the engine through a param path)

    def __post_init__(self) -> None:
        lo, hi = self.actions_per_video
        if self.clips_per_task < 1:
            raise SynthError(f"synthesize: clips_per_task={self.clips_per_task} must be >= 1")
        if not 1 <= lo <= hi:
            raise SynthError(
                f"synthesize: actions_per_video={self.actions_per_video} needs 1 <= min <= max"
            )
        if not self.fps or any(f <= 0 for f in self.fps):
            raise SynthError(
                f"synthesize: fps={self.fps} must be a non-empty list of positive rates"
            )
        for w, h in ((self.width, self.height), *self.frame_sizes):
            if not (16 <= w <= 640 and 16 <= h <= 480):
                raise SynthError(f"synthesize: resolution {w}x{h}; valid: 16..640 x 16..480")
        if self.viewpoints not in VIEWPOINTS:
            raise SynthError(f"synthesize: viewpoints={self.viewpoints!r}; valid: {list(VIEWPOINTS)}")
        if self.appearance not in APPEARANCES:
            raise SynthError(f"synthesize: appearance={self.appearance!r}; valid: {list(APPEARANCES)}")
        if self.composition not in COMPOSITIONS:
            raise SynthError(f"synthesize: composition={self.composition!r}; valid: {list(COMPOSITIONS)}")
        if self.free_motion not in FREE_MOTIONS:
            raise SynthError(f"synthesize: free_motion={self.free_motion!r}; valid: {list(FREE_MOTIONS)}")
        if not 1 <= self.participants <= 99:
            raise SynthError(f"synthesize: participants={self.participants}; valid: 1..99")
        for name in ("validation_fraction", "third_person_fraction", "left_hand_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise SynthError(f"synthesize: {name}={getattr(self, name)} must be in [0, 1]")
        if not 0.2 <= self.gap_seconds[0] <= self.gap_seconds[1]:
            raise SynthError(f"synthesize: gap_seconds={self.gap_seconds} needs 0.2 <= min <= max")

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> SynthParams:
        """Build from a stage's params dict (lists for tuples, ``noise`` as a dict)."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(params) - known)
        if unknown:
            raise SynthError(f"synthesize: unknown parameter(s) {unknown}; valid: {sorted(known)}")
        kw = dict(params)
        for key in ("actions_per_video", "gap_seconds"):
            if key in kw:
                kw[key] = tuple(kw[key])
        if "frame_sizes" in kw:
            try:
                kw["frame_sizes"] = tuple((int(w), int(h)) for w, h in kw["frame_sizes"])
            except (TypeError, ValueError):
                raise SynthError(f"synthesize: frame_sizes={kw['frame_sizes']!r} must be a list of [W, H]") from None
        if "fps" in kw:
            kw["fps"] = tuple(
                float(f)
                for f in (kw["fps"] if isinstance(kw["fps"], list | tuple) else [kw["fps"]])
            )
        if "noise" in kw:
            nk = set(MocapNoise.__dataclass_fields__)
            bad = sorted(set(kw["noise"]) - nk)
            if bad:
                raise SynthError(
                    f"synthesize: unknown noise parameter(s) {bad}; valid: {sorted(nk)}"
                )
            kw["noise"] = MocapNoise(**kw["noise"])
        return cls(**kw)


@dataclass
class VideoPlan:
    """Everything needed to record one video (deterministic from the seed)."""

    index: int
    video_id: str
    participant: str
    split: str
    camera: str
    side: str
    naming: str
    fps: float
    tasks: list[str]
    initial: dict[str, dict[str, float]]
    layout: kt.KitchenLayout
    width: int = 456
    height: int = 256


def _ranges(layout: kt.KitchenLayout) -> dict[tuple[str, str], float]:
    p = layout.params
    return {
        ("drawers", "top"): p["drawers"].travel,
        ("drawers", "bottom"): p["drawers"].travel,
        ("door", "hinge"): p["door"].max_angle,
        ("toaster", "hinge"): p["toaster"].max_angle,
    }


def plan_dataset(params: SynthParams) -> list[VideoPlan]:
    """The dataset's videos, in order (see the module docstring)."""
    rng = np.random.default_rng([params.seed, 7919])
    pool = {t: params.clips_per_task for t in TASK_IDS}
    drafts: list[tuple[list[str], dict[str, dict[str, float]], kt.KitchenLayout, int]] = []
    index = 0
    while sum(pool.values()) > 0:
        vrng = np.random.default_rng([params.seed, index, 17])
        layout = kt.sample_layout(vrng)
        if params.appearance == "varied":  # its own stream: the layout stays the one drawn above
            layout = kt.vary_appearance(layout, np.random.default_rng([params.seed, index, 29]))
        ranges = _ranges(layout)
        is_open = {part: bool(vrng.random() < 0.5) for part in ranges}
        init = {
            f"{kind}/{role}": (
                float(vrng.uniform(0.55, 0.9))
                if is_open[(kind, role)]
                else float(vrng.uniform(0.0, 0.03))
            )
            * hi
            for (kind, role), hi in ranges.items()
        }
        n_act = int(rng.integers(params.actions_per_video[0], params.actions_per_video[1] + 1))
        tasks: list[str] = []
        last_kind = None
        for _ in range(n_act):
            cands = []
            for tid in TASK_IDS:
                t = task(tid)
                if pool[tid] <= 0 or t.kind == last_kind:
                    continue
                if t.part is not None and is_open[(t.kind, t.part)] == bool(t.opens):
                    continue
                cands.append(tid)
            if not cands:
                break
            weights = np.array([pool[c] for c in cands], float)
            pick = cands[int(rng.choice(len(cands), p=weights / weights.sum()))]
            t = task(pick)
            if t.part is not None:
                is_open[(t.kind, t.part)] = bool(t.opens)
            pool[pick] -= 1
            tasks.append(pick)
            last_kind = t.kind
        if not tasks:  # only infeasible tasks left for this layout's states: flip a state and retry
            index += 1
            continue
        initial: dict[str, dict[str, float]] = {}
        for key, v in init.items():
            kind, role = key.split("/")
            initial.setdefault(kind, {})[role] = v
        drafts.append((tasks, initial, layout, index))
        index += 1
        if index > 100000:
            raise SynthError("synthesize: could not deal all tasks (planner did not converge)")
    n = len(drafts)
    order = rng.permutation(n)
    n_val = int(round(params.validation_fraction * n))
    val = set(order[:n_val].tolist())
    n_third = int(round(params.third_person_fraction * n))
    third = set(rng.permutation(n)[:n_third].tolist())
    n_left = int(round(params.left_hand_fraction * n))
    left = set(rng.permutation(n)[:n_left].tolist())
    # balanced, shuffled (so neither correlates with the other nor with the shards' round-robin)
    namings = [("video", "epic")[i % 2] for i in rng.permutation(n)]
    rates = [params.fps[i % len(params.fps)] for i in rng.permutation(n)]
    sizes_in = params.frame_sizes or ((params.width, params.height),)
    sizes = [sizes_in[i % len(sizes_in)] for i in rng.permutation(n)] if params.frame_sizes else [sizes_in[0]] * n
    plans: list[VideoPlan] = []
    per_participant: dict[str, int] = {}
    for k, (tasks, initial, layout, seed_index) in enumerate(drafts):
        pid = f"P{(k % params.participants) + 1:02d}"
        per_participant[pid] = per_participant.get(pid, 0) + 1
        vid = f"{pid}_{per_participant[pid]:02d}"
        layout = kt.KitchenLayout(**{**layout.__dict__, "initial_state": initial})
        if params.composition in ("varied", "single"):  # its own stream, so the plan above is unchanged
            acted = {task(t).kind for t in tasks}
            keep = 0.3 if params.composition == "varied" else 0.0  # single: only what the video acts on
            layout = kt.thin_layout(layout, acted, np.random.default_rng([params.seed, seed_index, 31]), keep)
            initial = layout.initial_state
        plans.append(
            VideoPlan(
                index=seed_index,
                video_id=vid,
                participant=pid,
                split="validation" if k in val else "train",
                camera="third" if k in third else "ego",
                side="left" if k in left else "right",
                naming=namings[k],
                fps=rates[k],
                tasks=tasks,
                initial=initial,
                layout=layout,
                width=int(sizes[k][0]),
                height=int(sizes[k][1]),
            )
        )
    return plans


@dataclass(frozen=True)
class ShardDirs:
    """Output folders of one shard (or of the merged result)."""

    epic: Path
    annotations: Path
    hands: Path
    truth: Path
    sheets: Path


def record_shard(
    params: SynthParams, plans: list[VideoPlan], out: ShardDirs, progress: Any = None
) -> dict[str, Any]:
    """Record ``plans`` into ``out``: videos, pickles, truth, thumbnails and this shard's annotation rows."""
    for d in (out.epic, out.annotations, out.hands, out.truth, out.sheets):
        d.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    videos: list[dict[str, Any]] = []
    frames = pickles = detected = 0
    iterable = progress(plans) if progress is not None else plans
    for plan in iterable:
        rng = np.random.default_rng([params.seed, plan.index, 29])
        kit = kt.build_kitchen(plan.layout, plan.side)
        data = kit.new_data()
        timeline = build_timeline(kit, data, plan.tasks, plan.side, rng, gap=params.gap_seconds,
                                  free_motion=params.free_motion)
        front_y, h = -plan.layout.counter_half[1], plan.layout.counter_height
        centres = [np.array([p.x, p.y, p.z]) for p in plan.layout.placements.values()]
        head = _camera(plan, timeline, rng, front_y, h, centres, params.viewpoints)
        settings = RecordSettings(
            fps=plan.fps, width=plan.width, height=plan.height, camera=plan.camera, naming=plan.naming,
            margin=params.pickle_margin, min_visible=params.min_visible, noise=params.noise,
            exclude_robot_range=params.viewpoints == "ego_locked",
        )  # fmt: skip
        rec = record_video(
            kit, timeline, head, settings, plan.video_id, plan.participant, plan.side, rng,
            out.epic / plan.participant / "videos" / f"{plan.video_id}.MP4",
            out.hands / plan.video_id / "mocap", out.truth / plan.video_id, centres,
        )  # fmt: skip
        frames += rec.frames
        pickles += rec.pickles
        detected += rec.detected
        for a in rec.actions:
            nid = f"{plan.video_id}_{a.index}"
            rows.append(
                {"narration_id": nid, "participant_id": plan.participant, "video_id": plan.video_id, "task": a.task,
                 "start_time": a.start_time, "stop_time": a.stop_time, "fps": plan.fps, "split": plan.split}
            )  # fmt: skip
            if a.index in rec.thumbnails:
                (out.sheets / a.task).mkdir(exist_ok=True)
                cv2.imwrite(str(out.sheets / a.task / f"{nid}.png"), rec.thumbnails[a.index])
        videos.append(
            {"video_id": plan.video_id, "participant_id": plan.participant, "split": plan.split, "camera": plan.camera,
             "hand": plan.side, "naming": plan.naming, "fps": plan.fps, "frames": rec.frames, "duration": rec.duration,
             "width": plan.width, "height": plan.height, "tasks": plan.tasks}
        )  # fmt: skip
    summary = {
        "rows": rows,
        "videos": videos,
        "frames": frames,
        "pickles": pickles,
        "detected": detected,
    }
    (out.annotations / "shard.json").write_text(
        json.dumps(summary, indent=1, sort_keys=True) + "\n"
    )
    return summary


def _camera(
    plan: VideoPlan,
    timeline: Any,
    rng: np.random.Generator,
    front_y: float,
    h: float,
    centres: list[np.ndarray],
    viewpoints: str = "ego_locked",
) -> cm.EgoHead | cm.ViewHead | cm.ThirdPerson:
    """The video's camera. ``robot_range``: a :class:`ViewHead` (one viewpoint per action);
    ``ego_locked``: egocentric heads redrawn until no frame falls in the robot camera's range."""
    if plan.camera == "ego" and viewpoints == "robot_range":
        fronts = [plan.layout.placements[a.task.kind].yaw for a in timeline.actions]
        return cm.sample_view_head(rng, fronts, plan.width, plan.height)
    if plan.camera == "third":
        third = cm.sample_third_person(rng, front_y, h)
        if cm.in_robot_range(third.pose(), centres):
            raise SynthError(
                f"synthesize: {plan.video_id}: third-person view falls in the robot camera's range"
            )
        return third
    times = frame_times(timeline.duration, plan.fps)
    foci = np.array([timeline.at(float(t)).focus for t in times])
    for _ in range(50):
        head = cm.sample_ego_head(rng)
        if not cm.ego_path_in_range(head, times, foci, front_y, h, centres):
            return head
    raise SynthError(
        f"synthesize: {plan.video_id}: no egocentric head path kept out of the robot camera's range"
    )


def _link_tree(src: Path, dst: Path) -> int:
    """Hard-link (or copy, across file systems) every file under ``src`` into ``dst``; returns the count."""
    count = 0
    for root, _, files in os.walk(src):
        rel = Path(root).relative_to(src)
        (dst / rel).mkdir(parents=True, exist_ok=True)
        for f in sorted(files):
            s, d = Path(root) / f, dst / rel / f
            try:
                os.link(s, d)
            except OSError:
                shutil.copyfile(s, d)
            count += 1
    return count


def merge_shards(
    shards: list[ShardDirs],
    out: ShardDirs,
    link_trees: bool = True,
    sheet_columns: int = 4,
    sheet_max: int = 12,
) -> dict[str, Any]:
    """Join shard outputs into ``out``: trees (unless ``link_trees`` is false: recorded in place),
    annotation CSVs, ``truth/videos.json``, ``truth/actions.json`` and contact sheets."""
    for d in (out.epic, out.annotations, out.hands, out.truth, out.sheets):
        d.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    videos: list[dict[str, Any]] = []
    totals = {"frames": 0, "pickles": 0, "detected": 0}
    for s in shards:
        summary = json.loads((s.annotations / "shard.json").read_text())
        rows += summary["rows"]
        videos += summary["videos"]
        for k in totals:
            totals[k] += summary[k]
        if link_trees:
            _link_tree(s.epic, out.epic)
            _link_tree(s.hands, out.hands)
            _link_tree(s.truth, out.truth)
    for split, name in (("train", "EPIC_100_train.csv"), ("validation", "EPIC_100_validation.csv")):
        epic.write_split(
            out.annotations / name,
            [epic.AnnotationRow(r["narration_id"], r["participant_id"], r["video_id"], r["task"], r["start_time"],
                                r["stop_time"], r["fps"]) for r in rows if r["split"] == split],
        )  # fmt: skip
    epic.write_video_info(
        out.annotations / "EPIC_100_video_info.csv",
        [(v["video_id"], v["duration"], v["fps"], v["width"], v["height"]) for v in videos],
    )
    videos.sort(key=lambda v: v["video_id"])
    (out.truth / "videos.json").write_text(
        json.dumps({v["video_id"]: v for v in videos}, indent=1, sort_keys=True) + "\n"
    )
    tasks_rows = sorted(rows, key=lambda r: r["narration_id"])
    (out.truth / "actions.json").write_text(
        json.dumps(
            {
                r["narration_id"]: {
                    "task": r["task"],
                    "split": r["split"],
                    "video_id": r["video_id"],
                }
                for r in tasks_rows
            },
            indent=1,
            sort_keys=True,
        )
        + "\n"
    )
    per_task = {t: 0 for t in TASK_IDS}
    for r in rows:
        per_task[r["task"]] += 1
    for t in TASK_IDS:
        thumbs = []
        for s in shards:
            d = s.sheets / t
            if d.is_dir():
                thumbs += sorted(d.glob("*.png"))
        thumbs = sorted(thumbs, key=lambda p: p.name)[:sheet_max]
        if thumbs:
            _contact_sheet(
                [cv2.imread(str(p)) for p in thumbs],
                [p.stem for p in thumbs],
                out.sheets / f"{t}.png",
                sheet_columns,
            )
    return {**totals, "videos": len(videos), "clips": len(rows), "per_task": per_task}


def _contact_sheet(images: list[np.ndarray], labels: list[str], path: Path, columns: int) -> None:
    """A grid of thumbnails with their narration ids."""
    h, w = images[0].shape[:2]
    rows = math.ceil(len(images) / columns)
    sheet = np.full((rows * (h + 14), columns * w, 3), 255, np.uint8)
    for i, (img, lab) in enumerate(zip(images, labels, strict=True)):
        r, c = divmod(i, columns)
        y = r * (h + 14)
        sheet[y + 14 : y + 14 + h, c * w : (c + 1) * w] = cv2.resize(img, (w, h))
        cv2.putText(
            sheet,
            lab,
            (c * w + 3, y + 11),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    cv2.imwrite(str(path), sheet)


__all__ += ["ShardDirs", "params_dict"]


def params_dict(params: SynthParams) -> dict[str, Any]:
    """The parameters as plain JSON types (stored in the truth output)."""
    return json.loads(json.dumps(asdict(params)))
