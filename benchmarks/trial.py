"""Benchmark: wall time of one robot trial, by part, and IK milliseconds per waypoint.

Run: ``MUJOCO_GL=egl .venv/bin/python benchmarks/trial.py [--per-task 5] [--width 320 --height 240]``.

One process pinned to one core. A trial = scene build (``RobotScene.make``),
initial and goal RGB-D renders, the oracle's trajectory, and its execution (IK
+ physics) through the deploy path, with the trials' fixed camera. The first
scene of each object kind compiles the model and creates its renderer (cached
per process); those one-off costs are reported separately and left out of the
per-trial medians. Target: median trial <= 0.3 s on one core.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from palmcast.deploy.execute import ExecuteParams, execute_trajectory  # noqa: E402
from palmcast.deploy.ik import PandaIK  # noqa: E402
from palmcast.trials.oracle import oracle_trajectory, true_calibration  # noqa: E402
from palmcast.world.robot import TASK_OBJECT, TASKS, RobotScene, SceneParams  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-task", type=int, default=5)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    params = SceneParams(width=args.width, height=args.height, randomize_camera=False)
    # the deploy setting the recorded figures were measured with (the oracle starts at the contact)
    at_contact = ExecuteParams(depth_rule="depth", surface_rows=0, grasp_at="first")
    ik = PandaIK()

    warm: dict[str, float] = {}
    for task in TASKS:  # one-off: compile each kind's model, create its renderer
        kind = TASK_OBJECT[task]
        if kind in warm:
            continue
        t0 = time.perf_counter()
        RobotScene.make(task, 0, params).render_rgbd()
        warm[kind] = time.perf_counter() - t0

    parts: dict[str, list[float]] = {
        "build": [],
        "render": [],
        "oracle": [],
        "execute": [],
        "trial": [],
    }
    per_task: dict[str, list[float]] = {t: [] for t in TASKS}
    cpu: list[float] = []  # process CPU seconds per trial: robust to a loaded machine
    ik_ms: list[float] = []
    wins = 0
    for task in TASKS:
        for seed in range(args.per_task):
            c0 = time.process_time()
            t0 = time.perf_counter()
            scene = RobotScene.make(task, 100 + seed, params)
            t1 = time.perf_counter()
            _, depth = scene.render_rgbd()
            scene.render_goal_rgbd()
            t2 = time.perf_counter()
            calib = true_calibration(scene)
            h = oracle_trajectory(scene, calib)
            t3 = time.perf_counter()
            r = execute_trajectory(scene, h, calib, at_contact, depth_image=depth, ik=ik)
            t4 = time.perf_counter()
            cpu.append(time.process_time() - c0)
            wins += r.success
            ik_ms += [float(v) for v in r.ik_ms]
            for k, v in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0), strict=True):
                parts[k].append(v)
            per_task[task].append(t4 - t0)

    n = len(parts["trial"])
    print(f"robot trial benchmark: {n} trials, {args.width}x{args.height}, one core")
    print(
        "one-off per kind (compile + renderer): "
        + ", ".join(f"{k} {v:.2f}s" for k, v in warm.items())
    )
    for k, v in parts.items():
        print(f"  median {k:8s} {1000 * statistics.median(v):7.1f} ms")
    for t, v in per_task.items():
        print(f"  {t:20s} median {1000 * statistics.median(v):6.1f} ms")
    waypoints = np.asarray(ik_ms)
    print(
        f"IK per waypoint (incl. sub-targets): median {np.median(waypoints):.2f} ms, "
        f"p90 {np.percentile(waypoints, 90):.2f} ms"
    )
    print(
        f"  median CPU time per trial {1000 * statistics.median(cpu):.1f} ms (process time; wall "
        "time above includes waiting when the machine is loaded)"
    )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"  load average during the run: {load:.1f} on {os.cpu_count()} cores")
    med = statistics.median(parts["trial"])
    print(
        f"oracle success {wins}/{n}; median trial {med:.3f} s (target <= 0.3 s): "
        f"{'OK' if med <= 0.3 else 'OVER'}"
    )


if __name__ == "__main__":
    main()
