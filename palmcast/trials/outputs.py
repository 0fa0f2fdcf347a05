"""The trials stage's procedure: a method's policy from its inputs, one shard's trials, and the merge.

Output directory layout: ``trials.csv`` (one row per trial, byte-stable),
``examples/<table>_<cell>_<index>.png`` (the initial image with the executed path),
and ``clips/<table>_<cell>_<index>.gif`` (the robot camera during the trial, when ``clips`` > 0).
Rerun recordings are a replay of chosen trials (the ``recordings`` stage), never made here.
"""

from __future__ import annotations

import shutil
import statistics
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from palmcast.deploy.inverse_projection import CameraCalibration
from palmcast.trials.design import MODEL_METHODS, policy_of
from palmcast.trials.errors import TrialsError
from palmcast.trials.policies import (
    ModelPolicy,
    OraclePolicy,
    Policy,
    RandomPolicy,
    SceneFlowPolicy,
)
from palmcast.trials.results import merge_csvs, write_csv
from palmcast.trials.runner import TrialRecord, TrialsConfig, draw_example, run_trials


def required_input(inputs: Mapping[str, Path], name: str, method: str) -> Path:
    if name not in inputs:
        raise TrialsError(f"trials[{method}].inputs.{name}: not bound in pipeline.yaml "
                          f"(inputs given: {sorted(inputs)})")
    return Path(inputs[name])


def _file(path: Path, name: str) -> Path:
    return path / name if path.is_dir() else path


def build_policy(inputs: Mapping[str, Path], method: str, cfg: TrialsConfig) -> Policy:
    """The method's policy from its inputs."""
    if policy_of(method) in MODEL_METHODS:
        model = _file(required_input(inputs, "model", method), "checkpoint.pt")
        backbone = _file(required_input(inputs, "features", method), "backbone.json")
        policy: Policy = ModelPolicy.load(method, model, backbone)
        want_goal = policy_of(method).startswith("goal")
        if policy.needs_goal != want_goal:
            raise TrialsError(
                f"trials[{method}].inputs.model: got a {'goal-conditioned' if policy.needs_goal else 'unconditional'} "
                f"model from {model}; bind train[{policy_of(method)}].model"
            )
        return policy
    if method == "scene_flow":
        return SceneFlowPolicy(cfg.scene_flow)
    if method == "random":
        labels = required_input(inputs, "labels", method)
        traj = np.load(labels / "trajectories.npy", allow_pickle=False)
        valid = np.load(labels / "valid.npy", allow_pickle=False)
        return RandomPolicy(traj, valid, cfg.table_xy)
    return OraclePolicy()


def limit_threads(n: int, method: str) -> None:
    """Trials parallelise over shards (processes): more threads per process only spin (measured 2x CPU).

    torch is imported only for the methods that run a model: importing it costs 2.3 CPU-s
    per process, and the oracle, random and scene-flow trials never use it.
    """
    import cv2

    cv2.setNumThreads(n)
    if policy_of(method) in MODEL_METHODS:
        import torch

        torch.set_num_threads(n)


def run_shard(method: str, inputs: Mapping[str, Path], cfg: TrialsConfig, specs: list, out: Path,
              progress: Callable[[Iterable[Any]], Iterable[Any]]) -> dict[str, Any]:
    """Run ``specs`` of ``method``; write trials.csv and the side outputs into ``out``; returns metrics."""
    limit_threads(cfg.threads, method)
    calib = CameraCalibration.from_json(_file(required_input(inputs, "calibration", method), "calibration.json"))
    policy = build_policy(inputs, method, cfg)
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
            write_gif(rec.frames, out / "clips" / f"{r.table}_{r.cell}_{r.index}.gif", rec.frame_rate, caption)

    results, timings = run_trials(method, specs, policy, calib, cfg, progress=progress, on_record=keep_example)
    write_csv(out / "trials.csv", results)
    walls = [w for w, _ in timings]
    cpus = [c for _, c in timings]
    return {
        "trials": len(results),
        "successes": sum(r.success for r in results),
        "seconds_per_trial_median": statistics.median(walls) if timings else 0.0,
        "cpu_seconds_per_trial_median": statistics.median(cpus) if timings else 0.0,
        "trials_per_second": len(timings) / sum(walls) if timings else 0.0,
        "trials_per_cpu_second": len(timings) / max(1e-9, sum(cpus)) if timings else 0.0,
        "undeployable": len(undeployable),
        "first_undeployable": undeployable[0] if undeployable else "",
        "gl_renderer": gl_renderer(),
    }


def gl_renderer() -> str:
    """The OpenGL renderer that draws the robot's images here ("llvmpipe (LLVM 15.0.6, 256 bits)"), or ""
    where none can be asked: another renderer draws other pixels, so results name it. Asked after the
    trials, in a context of its own; every render makes its own context current first."""
    try:
        import mujoco
        from OpenGL import GL

        ctx = mujoco.GLContext(8, 8)
        try:
            ctx.make_current()
            name = GL.glGetString(GL.GL_RENDERER)
        finally:
            ctx.free()
        return name.decode(errors="replace") if name else ""
    except Exception:  # noqa: BLE001 - no GL at all is an answer too, not a failed shard
        return ""


def merge_shards(parts: list[Path], out: Path) -> int:
    """Join the shards' tables (sorted, byte-stable) and side outputs; returns the number of trials."""
    (out / "examples").mkdir(parents=True, exist_ok=True)
    n = merge_csvs([p / "trials.csv" for p in parts], out / "trials.csv")
    for p in parts:
        for sub, pattern in (("examples", "*.png"), ("clips", "*.gif")):
            for f in sorted((p / sub).glob(pattern)):
                (out / sub).mkdir(exist_ok=True)
                shutil.copyfile(f, out / sub / f.name)
    return n
