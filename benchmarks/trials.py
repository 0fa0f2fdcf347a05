"""Benchmark: trials per second per core for each method, and the scene-flow estimate alone.

Run: ``MUJOCO_GL=egl .venv/bin/python benchmarks/trials.py [--per-cell 2] [--methods random,scene_flow,...] [--compare]``.
One process (one core). Deploys with the profile's ``trials.execute`` (``--profile``,
default smoke) as the study does. Uses the true camera as the calibration; the model
methods use a freshly initialised small model (its compute, not its skill) on the
packaged MobileNetV2 features; ``random`` draws from synthetic trajectories.
Prints each method's median wall and CPU seconds per trial, mean CPU seconds per trial
and trials per CPU second (= trials/s/core on an idle core; CPU time is robust to other
load), then the cost of recording a trial as a GIF clip (``trials.clips``): the oracle's
trials again with every one recorded, as a ratio of CPU time to the unrecorded run.
``--compare`` also runs every trial on the former code path (`palmcast.trials.reference`:
two-pass RGB-D, ``mink.solve_ik``, per-sub-target Slerp), alternating with the current one
trial by trial in the same process, checks that both give the same rows, and prints the
ratio of their mean CPU seconds per trial (before / after).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from palmcast.deploy.inverse_projection import CameraCalibration  # noqa: E402
from palmcast.trials.design import METHODS  # noqa: E402
from palmcast.trials.policies import ModelPolicy, OraclePolicy, RandomPolicy, SceneFlowPolicy  # noqa: E402
from palmcast.trials.reference import reference_path  # noqa: E402
from palmcast.trials.runner import TrialsConfig, run_trials  # noqa: E402
from palmcast.world.robot import RobotScene, SceneParams  # noqa: E402


def synthetic_pool(n: int = 64, t: int = 7) -> np.ndarray:
    rng = np.random.default_rng(0)
    traj = np.zeros((n, t, 8))
    traj[:, :, 0] = rng.uniform(0.3, 0.7, (n, 1)) + np.cumsum(rng.normal(0, 0.02, (n, t)), 1)
    traj[:, :, 1] = rng.uniform(0.3, 0.7, (n, 1)) + np.cumsum(rng.normal(0, 0.02, (n, t)), 1)
    traj[:, :, 2] = 0.3
    traj[:, :, 5:8] = rng.normal(0, 0.3, (n, 1, 3))
    return traj


def model_policy(name: str):  # noqa: ANN201
    import torch

    from palmcast.features import encode_images, load_backbone
    from palmcast.forecast.model import ModelConfig, TrajectoryModel

    backbone = load_backbone({"arch": "mobilenet_v2", "weights": "packaged", "input_size": [128, 128]})
    tokens = encode_images(backbone, [np.zeros((240, 320, 3), np.uint8)])
    torch.manual_seed(0)
    cfg = ModelConfig(token_dim=tokens.shape[2], num_tokens=tokens.shape[1], goal=name.startswith("goal"))
    return ModelPolicy(name, TrajectoryModel(cfg).eval(), backbone, encode_images)


def profile_execute(profile: str) -> dict:
    """``trials.execute`` as a pipeline.yaml profile resolves it for its trials."""
    from palmcast.engine.resolve import resolve
    from palmcast.engine.spec import load_spec

    plan = resolve(load_spec(Path(__file__).resolve().parents[1] / "pipeline.yaml", None), profile)
    return dict(plan.instances["trials[uncond]"].params.get("execute", {}))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--per-cell", type=int, default=2)
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--profile", default="smoke", help="whose trials.execute to deploy with")
    ap.add_argument("--compare", action="store_true", help="also run the former code path; print before/after")
    ap.add_argument("--clip-fps", type=float, default=None,
                    help="also time recorded trials at this GIF frame rate (a result-changing option, for the record)")
    args = ap.parse_args()
    execute = profile_execute(args.profile)
    print(f"deploy: {execute}")
    import torch

    torch.set_num_threads(1)
    scene = RobotScene.make("open_door", 0, SceneParams(randomize_camera=False))
    calib = CameraCalibration(scene.camera_intrinsics(), scene.image_size, scene.camera_to_base())
    cfg = TrialsConfig.from_params({"trials_per_cell": args.per_cell, "table3_trials": 1, "execute": execute})
    # one-off costs (each kind's model compile and renderer) before any timed trial
    for spec in {s.cell.tasks[0]: s for s in cfg.specs("oracle") + cfg.specs("goal")}.values():
        RobotScene.make(spec.task, spec.seed, cfg.scene, preset=spec.cell.scene).render_rgbd()
    modes = [("current", contextlib.nullcontext)] + ([("reference", reference_path)] if args.compare else [])
    head = f"{'method':<11} {'trials':>6} {'median wall s':>14} {'median CPU s':>13} {'mean CPU s':>11} {'trials/CPU-s':>13}"
    print(head + (f" {'ref mean CPU s':>15} {'before/after':>13}" if args.compare else ""))
    cpu_of: dict[str, float] = {}
    ratios: list[tuple[float, float]] = []
    for m in args.methods.split(","):
        if m == "random":
            pol = RandomPolicy(synthetic_pool(), np.ones((64, 7), bool), cfg.table_xy)
        elif m == "scene_flow":
            pol = SceneFlowPolicy()
        elif m == "oracle":
            try:
                pol = OraclePolicy()
            except ImportError as e:
                print(f"{m:<11} skipped: {e}")
                continue
        else:
            pol = model_policy(m)
        specs = cfg.specs(m)
        got: dict[str, tuple[list, list[tuple[float, float]]]] = {name: ([], []) for name, _ in modes}
        for spec in specs:  # the two paths alternate trial by trial: the same load for both
            for name, mode in modes:
                with mode():
                    r, t = run_trials(m, [spec], pol, calib, cfg)
                got[name][0].extend(r)
                got[name][1].extend(t)
        results, t = got["current"]
        wall, cpu = [w for w, _ in t], [c for _, c in t]
        cpu_of[m] = statistics.median(cpu)
        line = (f"{m:<11} {len(t):>6} {statistics.median(wall):>14.3f} {statistics.median(cpu):>13.3f} "
                f"{statistics.mean(cpu):>11.3f} {len(t) / sum(cpu):>13.2f}")
        if args.compare:
            ref_results, ref_t = got["reference"]
            if [r.row() for r in ref_results] != [r.row() for r in results]:
                raise SystemExit(f"{m}: the reference code path gave other rows")
            ref_cpu = statistics.mean(c for _, c in ref_t)
            ratios.append((ref_cpu, statistics.mean(cpu)))
            line += f" {ref_cpu:>15.3f} {ref_cpu / statistics.mean(cpu):>12.2f}x"
        print(line)
    if ratios:
        before, after = sum(b for b, _ in ratios), sum(a for _, a in ratios)
        print(f"all methods (rows identical): mean CPU per trial {before / len(ratios):.3f} s before, "
              f"{after / len(ratios):.3f} s after, {before / after:.2f}x")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if "oracle" in cpu_of:
        for fps in (None, *([args.clip_fps] if args.clip_fps else [])):
            rec = TrialsConfig.from_params({"trials_per_cell": args.per_cell, "table3_trials": 1, "clips": args.per_cell,
                                            "clip_fps": fps, "execute": execute})
            _, t = run_trials("oracle", rec.specs("oracle"), OraclePolicy(), calib, rec)
            c = statistics.median(x for _, x in t)
            rate = "one frame per control step" if fps is None else f"clip_fps {fps:g} (changes the GIFs, not the rows)"
            print(f"oracle with a GIF clip of every trial, {rate}: median CPU {c:.3f} s, "
                  f"{c / cpu_of['oracle']:.2f}x unrecorded")

if __name__ == "__main__":
    main()
