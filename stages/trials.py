"""Stage `trials[method]`: run one method's simulated trials on the paper's table cells (sharded).

Variants (foreach): ``uncond goal uncond-30 goal-30 scene_flow random oracle``.
Inputs: ``calibration`` (calibrate's directory with calibration.json) for all;
``model`` (train[v]'s directory with checkpoint.pt) and ``features`` (with
backbone.json) for the model variants; ``labels`` (trajectories.npy, valid.npy)
for ``random``. Output ``trials``: ``trials.csv`` (one row per trial, byte-stable)
``examples/<table>_<cell>_<index>.png`` (the initial image with the executed path)
when ``record`` > 0, ``recordings/<table>_<cell>_<index>.rrd`` (rerun) and, when
``clips`` > 0, ``clips/<table>_<cell>_<index>.gif`` (the robot camera during the trial).
Params: `palmcast.trials.runner.TrialsConfig`.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import shutil  # noqa: E402
import statistics  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from palmcast.deploy.inverse_projection import CameraCalibration  # noqa: E402
from palmcast.engine import StageContext  # noqa: E402
from palmcast.scene_flow import FlowParams  # noqa: E402
from palmcast.trials.design import MODEL_METHODS, check_method  # noqa: E402
from palmcast.trials.errors import TrialsError  # noqa: E402
from palmcast.trials.policies import (  # noqa: E402
    ModelPolicy,
    OraclePolicy,
    Policy,
    RandomPolicy,
    SceneFlowPolicy,
)
from palmcast.trials.results import cell_metrics, merge_csvs, read_csv, write_csv  # noqa: E402
from palmcast.trials.runner import TrialRecord, TrialsConfig, draw_example, run_trials  # noqa: E402


def _input(ctx: StageContext, name: str, method: str) -> Path:
    if name not in ctx.inputs:
        raise TrialsError(
            f"stages/trials.py: trials[{method}] needs input '{name}'; bind it in pipeline.yaml "
            f"(inputs given: {sorted(ctx.inputs)})"
        )
    return Path(ctx.inputs[name])


def _file(path: Path, name: str) -> Path:
    return path / name if path.is_dir() else path


def build_policy(ctx: StageContext, method: str, cfg: TrialsConfig) -> Policy:
    """The method's policy from its inputs."""
    if method in MODEL_METHODS:
        model = _file(_input(ctx, "model", method), "checkpoint.pt")
        backbone = _file(_input(ctx, "features", method), "backbone.json")
        policy: Policy = ModelPolicy.load(method, model, backbone)
        want_goal = method.startswith("goal")
        if policy.needs_goal != want_goal:
            raise TrialsError(
                f"stages/trials.py: trials[{method}] got a {'goal-conditioned' if policy.needs_goal else 'unconditional'} "
                f"model from {model}; bind train[{method}].model"
            )
        return policy
    if method == "scene_flow":
        sf = dict(cfg.scene_flow)
        gain = float(sf.pop("gain", 1.0))
        horizon = int(sf.pop("horizon", 7))
        return SceneFlowPolicy(FlowParams(**sf), horizon, gain)
    if method == "random":
        labels = _input(ctx, "labels", method)
        traj = np.load(labels / "trajectories.npy", allow_pickle=False)
        valid = np.load(labels / "valid.npy", allow_pickle=False)
        return RandomPolicy(traj, valid, cfg.table_xy)
    return OraclePolicy()


def _limit_threads(n: int) -> None:
    """Trials parallelise over shards (processes): more threads per process only spin (measured 2x CPU)."""
    import cv2
    import torch

    torch.set_num_threads(n)
    cv2.setNumThreads(n)


def run(ctx: StageContext) -> None:
    """Run this shard's slice of the method's trial plan; write ``trials/trials.csv``."""
    method = check_method(str(ctx.variant if ctx.variant is not None else ctx.params.get("method")))
    cfg = TrialsConfig.from_params({k: v for k, v in ctx.params.items() if k != "method"})
    _limit_threads(cfg.threads)
    calib = CameraCalibration.from_json(_file(_input(ctx, "calibration", method), "calibration.json"))
    specs = cfg.specs(method)
    if ctx.shard is not None:
        specs = ctx.shard.take(specs)
    policy = build_policy(ctx, method, cfg)
    out = Path(ctx.outputs["trials"])
    (out / "examples").mkdir(parents=True, exist_ok=True)

    undeployable: list[str] = []

    def keep_example(rec: TrialRecord) -> None:
        r = rec.result
        if rec.invalid:
            undeployable.append(rec.invalid)
        if r.index < cfg.examples:
            draw_example(rec, out / "examples" / f"{r.table}_{r.cell}_{r.index}.png")
        if rec.frames:
            from palmcast.trials.movie import write_gif

            caption = f"{r.method} {r.cell}#{r.index} {'ok' if r.success else r.failure_mode}"
            write_gif(rec.frames, out / "clips" / f"{r.table}_{r.cell}_{r.index}.gif", cfg.clip_fps, caption)
        if r.index < cfg.record:
            from palmcast.trials.recording import write_recording

            (out / "recordings").mkdir(exist_ok=True)
            write_recording(rec, out / "recordings" / f"{r.table}_{r.cell}_{r.index}.rrd")

    results, timings = run_trials(
        method, specs, policy, calib, cfg,
        progress=lambda it: ctx.progress(it, total=len(specs), desc=f"trials[{method}]"),
        on_record=keep_example,
    )
    write_csv(out / "trials.csv", results)
    ctx.log_metrics(
        trials=len(results),
        successes=sum(r.success for r in results),
        seconds_per_trial_median=statistics.median(w for w, _ in timings) if timings else 0.0,
        cpu_seconds_per_trial_median=statistics.median(c for _, c in timings) if timings else 0.0,
        trials_per_second=len(timings) / sum(w for w, _ in timings) if timings else 0.0,
        trials_per_cpu_second=len(timings) / max(1e-9, sum(c for _, c in timings)) if timings else 0.0,
        undeployable=len(undeployable),
        first_undeployable=undeployable[0] if undeployable else "",
    )


def merge(ctx: StageContext) -> None:
    """Join the shards' tables (sorted, byte-stable) and example images."""
    out = Path(ctx.outputs["trials"])
    (out / "examples").mkdir(parents=True, exist_ok=True)
    parts = [Path(s["trials"]) for s in ctx.shard_outputs]
    merge_csvs([p / "trials.csv" for p in parts], out / "trials.csv")
    for p in parts:
        for png in sorted((p / "examples").glob("*.png")):
            shutil.copyfile(png, out / "examples" / png.name)
        for gif in sorted((p / "clips").glob("*.gif")):
            (out / "clips").mkdir(exist_ok=True)
            shutil.copyfile(gif, out / "clips" / gif.name)
        for rrd in sorted((p / "recordings").glob("*.rrd")):
            (out / "recordings").mkdir(exist_ok=True)
            shutil.copyfile(rrd, out / "recordings" / rrd.name)
    ctx.log_metrics(**cell_metrics(read_csv(out / "trials.csv")))  # k/n per cell, per table, in total
