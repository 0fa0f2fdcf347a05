"""The evaluate stage's procedure: sample one trained model on validation clips against baselines.

Every method gets K samples per validation clip: the model (prior samples),
``zero_motion`` (K training starts held still), ``random_train`` (K random training
trajectories), ``nearest_neighbours`` (the K training clips nearest in feature space),
and ``noise`` (a decoder that outputs noise with the model's spread; a sanity check
that must not look skilful). A goal-conditioned model is also sampled with every clip
given another clip's goal (``goal_ablation``), on validation clips and on the clips it
was trained on. The metric functions themselves are in `palmcast.forecast.evaluate`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2

from palmcast.data.clips import frame_paths
from palmcast.features import encode_loaded, load_backbone
from palmcast.features.clip_tokens import clip_image
from palmcast.forecast import evaluate as ev
from palmcast.forecast.checkpoint import load_checkpoint
from palmcast.forecast.figures import draw_forecast
from palmcast.forecast.robot_view import load_views, robot_view_markdown, robot_view_metrics
from palmcast.forecast.train import VAL_SPLITS, load_study, subset_rows
from palmcast.runtime.device import check_device_name, configure, fits_in_memory, resolve_device
from palmcast.runtime.threads import pin_threads

BASELINES = ("zero_motion", "random_train", "nearest_neighbours")


@dataclass(frozen=True)
class EvaluateParams:
    """``evaluate.*``: K samples per clip (20 in the paper), the sampling seed, figures to draw, the device,
    the contact row and the CPU threads (pinned, so the metrics do not depend on the worker)."""

    num_samples: int = 20
    seed: int = 0
    figures: int = 4
    device: str = "auto"  # where the K samples of every clip are drawn (palmcast.runtime.device)
    contact_row: int = 3  # 1-based: the forecast row that grasps (smoke clips start two rows before contact)
    threads: int = 1  # torch, OpenCV and OpenBLAS threads (palmcast.runtime.threads), as train.train.threads

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> EvaluateParams:
        p = dict(params)
        out = cls(int(p.pop("num_samples", 20)), int(p.pop("seed", 0)), int(p.pop("figures", 4)),
                  check_device_name(p.pop("device", "auto"), "evaluate.device"), int(p.pop("contact_row", 3)),
                  p.pop("threads", 1))
        if p:
            raise ev.EvaluationError(f"evaluate.{sorted(p)[0]}: unknown parameter; "
                                     "valid: num_samples, seed, figures, device, contact_row, threads")
        if out.contact_row < 1:
            raise ev.EvaluationError(f"evaluate.contact_row: {out.contact_row} must be >= 1 (1-based row of h)")
        if not isinstance(out.threads, int) or isinstance(out.threads, bool) or out.threads < 1:
            raise ev.EvaluationError(f"evaluate.threads: {out.threads!r} must be an int >= 1")
        return out


def hand_free_frames(truth: Path, clips: list[dict[str, str]]) -> dict[int, Path]:
    """Row -> the smoke world's hand-free render of that clip's first frame, where one exists.

    synthesize writes ``truth/<video_id>/frames/<action index:03d>_first.png``, the action
    index being the last field of the EPIC narration_id (``P01_01_7`` -> 7).
    """
    found = {}
    for i, r in enumerate(clips):
        nid, vid = r.get("narration_id", ""), r.get("video_id", "")
        tail = nid.rsplit("_", 1)[-1]
        if vid and tail.isdigit():
            path = truth / vid / "frames" / f"{int(tail):03d}_first.png"
            if path.is_file():
                found[i] = path
    return found


def task_id(row: dict[str, str]) -> str:
    """The task of a clip: the task id whose EPIC narration it carries, else its narration in snake case."""
    from palmcast.synth.vocabulary import TASKS

    narration = " ".join(row.get("narration", "").lower().split())
    by_narration = {t.narration: t.id for t in TASKS}
    return by_narration.get(narration) or "_".join(narration.split()) or f"{row.get('verb', '')}_{row.get('noun', '')}"


def trained_rows(model_dir: Path, train_rows):
    """The training clips this model saw: train's seeded ``fraction`` subset, read from its config.json."""
    path = model_dir / "config.json"
    try:
        cfg = json.loads(path.read_text(encoding="utf-8"))["train"]
        fraction, subset_seed = float(cfg["fraction"]), int(cfg["subset_seed"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ev.EvaluationError(f"{path}: cannot read train.fraction and train.subset_seed ({exc!r}); "
                                 "the train stage writes them beside checkpoint.pt") from exc
    return train_rows[subset_rows(len(train_rows), fraction, subset_seed)]


def evaluate_model(model_dir: Path, features_dir: Path, labels_dir: Path, truth_dir: Path | None,
                   clips_dir: Path | None, params: EvaluateParams, variant: str | None, out: Path,
                   views_dir: Path | None = None) -> dict[str, Any]:
    """Write ``metrics.json``, ``metrics.md`` (and ``trajectories/``) into ``out``; returns headline metrics."""
    dev = resolve_device(params.device, "evaluate.device")
    configure(dev)
    pin_threads(params.threads)  # the same bytes locally (all cores) and in a Ray task (its reserved CPUs)
    model = load_checkpoint(model_dir / "checkpoint.pt").to(dev)  # K samples per clip batched on the device
    with fits_in_memory(dev, "evaluate.num_samples", params.num_samples):
        return _evaluate(model, model_dir, features_dir, labels_dir, truth_dir, clips_dir, params, variant, out,
                         views_dir)


def _evaluate(model, model_dir: Path, features_dir: Path, labels_dir: Path, truth_dir: Path | None,
              clips_dir: Path | None, params: EvaluateParams, variant: str | None, out: Path,
              views_dir: Path | None) -> dict[str, Any]:
    k, seed = params.num_samples, params.seed
    study = load_study(features_dir, labels_dir)
    tr, va = study.rows(("train",)), study.rows(VAL_SPLITS)
    if len(va) == 0:
        raise ev.EvaluationError(f"{labels_dir / 'clips.csv'}: no validation clips (split 'validation')")
    goal = model.cfg.goal
    val_goal = study.goal[va] if goal else None
    samples = model.sample_batch(study.first[va], val_goal, k, seed)  # (n, K, T, 8)
    n = len(va)
    desc_tr = ev.descriptor(study.first[tr], study.goal[tr] if goal else None)
    desc_va = ev.descriptor(study.first[va], val_goal)
    methods = {
        "model": samples,
        "zero_motion": ev.zero_motion(study.traj[tr], study.valid[tr], n, k, seed),
        "random_train": ev.random_trajectories(study.traj[tr], study.valid[tr], n, k, seed),
        "nearest_neighbours": ev.nearest_neighbours(desc_tr, study.traj[tr], study.valid[tr], desc_va, k),
        "noise": ev.noise_like(samples, study.traj[tr], study.valid[tr], seed),
    }
    tasks = [task_id(study.clips[i]) for i in va]
    table = ev.compare(methods, study.traj[va], study.valid[va], tasks)
    verdict = {"model": ev.beats(table, "model", BASELINES), "noise": ev.beats(table, "noise", BASELINES)}
    hand_free = None
    if truth_dir is not None:  # smoke profile: the deployment condition, a first frame without a hand
        hand_free = hand_free_start(truth_dir, features_dir, model, study, va, k, seed)
    ablation = None
    if goal:  # a shuffle needs two clips; a split with fewer is left out
        splits = {"validation": (va, samples), "training": (trained_rows(model_dir, tr), None)}
        ablation = {name: ev.goal_ablation(model, study.first[rows], study.goal[rows], study.traj[rows],
                                           study.valid[rows], k, seed, own)
                    for name, (rows, own) in splits.items() if len(rows) >= 2} or None
    robot_view = None
    if views_dir is not None:  # the first link of deployment: the contact on the trials' own images
        if not 1 <= params.contact_row <= study.traj.shape[1]:
            raise ev.EvaluationError(f"evaluate.contact_row: {params.contact_row} is not a row of h "
                                     f"(1..{study.traj.shape[1]})")
        backbone = load_backbone(features_dir / "backbone.json", device=model.start_mean.device)
        views = load_views(views_dir, "table2" if goal else "table1", backbone, goal)
        if views is not None:
            robot_view = robot_view_metrics(model, study, trained_rows(model_dir, tr), views,
                                            params.contact_row - 1, k, seed)
    out.mkdir(parents=True, exist_ok=True)
    record = {"variant": variant, "num_samples": k, "seed": seed, "methods": table, "beats_baselines": verdict,
              "hand_free_start": hand_free, "goal_ablation": ablation, "robot_view": robot_view}
    (out / "metrics.json").write_text(json.dumps(record, indent=2, sort_keys=True, default=float) + "\n")
    (out / "metrics.md").write_text(metrics_markdown(table, k, variant, verdict, hand_free, ablation)
                                    + ("\n" + robot_view_markdown(robot_view) if robot_view else ""))
    if clips_dir is not None and params.figures > 0:
        draw_forecasts(clips_dir, study, va, samples, out / "trajectories", params.figures)
    o = table["model"]["overall"]
    extra = {}
    if robot_view:
        extra = {"robot_contact_error": round(robot_view["model"]["contact_error"], 5)}
    return {**{m: round(float(o[m]), 5) for m in ("ade_best", "ade_mean", "start_mean", "spread")}, **extra,
            "beats_baselines": bool(all(verdict["model"].values())), "clips": int(n)}


def metrics_markdown(table, k: int, variant: str | None, verdict, hand_free, ablation) -> str:
    md = ev.markdown(table, k, f"Forecasting on validation clips: {variant or 'model'}")
    wins = [m for m, v in verdict["model"].items() if v]
    losses = [m for m, v in verdict["model"].items() if not v]
    md += (f"\nThe model has a lower error than each of the {len(BASELINES)} baselines ({', '.join(BASELINES)}; "
           "noise is a sanity check, not a baseline) on: " + (", ".join(wins) or "none")
           + "; not on: " + (", ".join(losses) or "none") + ".\n")
    if hand_free:
        md += ("\n### Start point on hand-free first frames (the deployment condition)\n\n"
               f"{hand_free['clips']} validation clips; error of the sampled h_1 to the labelled start, "
               "mean over K (best of K):\n\n"
               f"- hand visible: {hand_free['with_hand']['start_mean']:.4f} ({hand_free['with_hand']['start_best']:.4f})\n"
               f"- hand-free: {hand_free['hand_free']['start_mean']:.4f} ({hand_free['hand_free']['start_best']:.4f})\n")
    if ablation:
        md += ("\n### Does the model read its goal image?\n\n"
               "The same clips sampled with their own goal image and with another clip's (a seeded "
               "shuffle); training clips are the ones this variant was trained on.\n\n"
               + ev.goal_ablation_markdown(ablation))
    return md


def draw_forecasts(clips_dir: Path, study, va, samples, out: Path, count: int) -> None:
    """The first ``count`` validation clips with a labelled start: samples vs labels on frame 1."""
    frames = frame_paths(clips_dir)
    out.mkdir(parents=True, exist_ok=True)
    chosen = [j for j, i in enumerate(va) if study.valid[i, 0] and study.clips[i]["clip_id"] in frames][:count]
    for j in chosen:
        i = va[j]
        clip_id = study.clips[i]["clip_id"]
        bgr = cv2.imread(str(frames[clip_id][0]), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ev.EvaluationError(f"{frames[clip_id][0]}: unreadable clip frame")
        draw_forecast(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), samples[j], study.traj[i], study.valid[i],
                      out / f"{clip_id}.png", f"{clip_id} {task_id(study.clips[i])}")


def hand_free_start(truth: Path, features_dir: Path, model, study, va, k: int, seed: int) -> dict | None:
    """Start-point error on hand-free renders of the validation clips' first frames vs with the hand."""
    frames = hand_free_frames(truth, [study.clips[i] for i in va])
    rows = [j for j in sorted(frames) if study.valid[va[j], 0]]
    if not rows:
        return None
    backbone = load_backbone(features_dir / "backbone.json", device=model.start_mean.device)
    sel = va[rows]
    flip = [study.clips[i].get("mirrored") == "1" for i in sel]  # as the features stage saw the clip
    tokens = encode_loaded(backbone, lambda m: clip_image(frames[rows[m]], flip[m]), len(rows))  # (n, L, C)
    goal = study.goal[sel] if model.cfg.goal else None
    true_xy = study.traj[sel, 0, :2]
    free = model.sample_batch(tokens, goal, k, seed)[:, :, 0]  # (n, K, 8)
    seen = model.sample_batch(study.first[sel], goal, k, seed)[:, :, 0]
    return {"clips": len(rows), "hand_free": ev.start_point_error(free, true_xy),
            "with_hand": ev.start_point_error(seen, true_xy)}
