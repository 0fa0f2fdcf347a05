"""Stage `evaluate[variant]`: forecasting metrics of one trained model against three baselines.

Inputs: ``model`` (train[variant]), ``features``, ``labels``. Output ``metrics``:
``metrics.json`` (overall and per-task numbers of every method) and ``metrics.md``.
Optional input ``truth`` (smoke world): start-point error on hand-free renders of the
validation clips' first frames too. Optional input ``clips``: ``metrics/trajectories/<clip_id>.png``,
the K samples drawn over the first frame beside the labelled path, for ``figures`` validation clips.
Params: ``num_samples`` (K, 20 in the paper), ``seed``, ``figures`` (default 4). Every method gets K samples per
validation clip: the model (prior samples), ``zero_motion`` (K training starts held
still), ``random_train`` (K random training trajectories), ``nearest_neighbours``
(the K training clips nearest in feature space), and ``noise`` (a decoder that
outputs noise with the model's spread; a sanity check that must not look skilful).
A goal-conditioned model is also sampled with every clip given another clip's goal
(``goal_ablation`` in metrics.json), on validation clips and on the clips it was trained
on: does it read the goal image, and does that carry over to clips it has not seen?
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2

from palmcast import evaluate as ev
from palmcast.clips import frame_paths
from palmcast.engine import StageContext
from palmcast.features import encode_paths, load_backbone
from palmcast.forecast_figures import draw_forecast
from palmcast.model import load_checkpoint
from palmcast.train import VAL_SPLITS, load_study, subset_rows

BASELINES = ("zero_motion", "random_train", "nearest_neighbours")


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


def run(ctx: StageContext) -> None:
    p = dict(ctx.params)
    k = int(p.pop("num_samples", 20))
    seed = int(p.pop("seed", 0))
    figures = int(p.pop("figures", 4))
    if p:
        raise ev.EvaluationError(
            f"evaluate[{ctx.variant}]: unknown params {sorted(p)}; valid: num_samples, seed, figures")
    model = load_checkpoint(Path(ctx.inputs["model"]) / "checkpoint.pt")
    study = load_study(Path(ctx.inputs["features"]), Path(ctx.inputs["labels"]))
    tr, va = study.rows(("train",)), study.rows(VAL_SPLITS)
    if len(va) == 0:
        raise ev.EvaluationError("no validation clips (split 'validation') in labels' clips.csv")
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
    if "truth" in ctx.inputs:  # smoke profile: the deployment condition, a first frame without a hand
        hand_free = _hand_free(ctx, model, study, va, k, seed)
    ablation = None
    if goal:  # a shuffle needs two clips; a split with fewer is left out
        splits = {"validation": (va, samples), "training": (trained_rows(Path(ctx.inputs["model"]), tr), None)}
        ablation = {name: ev.goal_ablation(model, study.first[rows], study.goal[rows], study.traj[rows],
                                           study.valid[rows], k, seed, own)
                    for name, (rows, own) in splits.items() if len(rows) >= 2} or None
    out = Path(ctx.outputs["metrics"])
    out.mkdir(parents=True, exist_ok=True)
    record = {"variant": ctx.variant, "num_samples": k, "seed": seed, "methods": table, "beats_baselines": verdict,
              "hand_free_start": hand_free, "goal_ablation": ablation}
    (out / "metrics.json").write_text(json.dumps(record, indent=2, sort_keys=True, default=float) + "\n")
    md = ev.markdown(table, k, f"Forecasting on validation clips: {ctx.variant or 'model'}")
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
    (out / "metrics.md").write_text(md)
    if "clips" in ctx.inputs and figures > 0:
        _draw_forecasts(Path(ctx.inputs["clips"]), study, va, samples, out / "trajectories", figures)
    o = table["model"]["overall"]
    ctx.log_metrics(**{m: round(float(o[m]), 5) for m in ("ade_best", "ade_mean", "start_mean", "spread")},
                    beats_baselines=bool(all(verdict["model"].values())), clips=int(n))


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


def _draw_forecasts(clips_dir: Path, study, va, samples, out: Path, count: int) -> None:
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


def _hand_free(ctx: StageContext, model, study, va, k: int, seed: int) -> dict | None:
    """Start-point error on hand-free renders of the validation clips' first frames vs with the hand."""
    frames = hand_free_frames(Path(ctx.inputs["truth"]), [study.clips[i] for i in va])
    rows = [j for j in sorted(frames) if study.valid[va[j], 0]]
    if not rows:
        return None
    backbone = load_backbone(Path(ctx.inputs["features"]) / "backbone.json")
    tokens = encode_paths(backbone, [frames[j] for j in rows])  # (n, L, C)
    sel = va[rows]
    goal = study.goal[sel] if model.cfg.goal else None
    true_xy = study.traj[sel, 0, :2]
    free = model.sample_batch(tokens, goal, k, seed)[:, :, 0]  # (n, K, 8)
    seen = model.sample_batch(study.first[sel], goal, k, seed)[:, :, 0]
    return {"clips": len(rows), "hand_free": ev.start_point_error(free, true_xy),
            "with_hand": ev.start_point_error(seen, true_xy)}
