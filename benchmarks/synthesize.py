"""Benchmark: smoke-world rendering — frames per second and seconds per clip, one process.

Run: ``MUJOCO_GL=egl .venv/bin/python benchmarks/synthesize.py [--clips-per-task 2] [--repeats 3]``.
Records a small dataset (one shard, all videos) into a temporary folder per
repeat and prints medians: frames rendered per second (all outputs included:
MP4, pickles, truth, hand-free renders), frames per CPU-second, seconds per
labelled clip, and the bare render rate of one kitchen view (no outputs).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import palmcast  # noqa: E402,F401  (sets MUJOCO_GL before mujoco is imported)

os.environ.setdefault("LP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from palmcast.synth.dataset import ShardDirs, SynthParams, plan_dataset, record_shard  # noqa: E402
from palmcast.world import kitchen as kt  # noqa: E402


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def bare_render_fps(width: int, height: int, frames: int = 60) -> float:
    kit = kt.build_kitchen(kt.sample_layout(np.random.default_rng(0)), "right")
    data = kit.new_data()
    kit.model.cam_pos[kit.camera_id] = [0.0, -0.75, kit.layout.counter_height + 0.55]
    mujoco.mj_kinematics(kit.model, data)
    mujoco.mj_camlight(kit.model, data)
    r = mujoco.Renderer(kit.model, height, width)
    t0 = time.perf_counter()
    for _ in range(frames):
        r.update_scene(data, kit.camera_id)
        kt.render_flags(r.scene)
        r.render()
    dt = time.perf_counter() - t0
    r.close()
    return frames / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--clips-per-task", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--width", type=int, default=456)
    ap.add_argument("--height", type=int, default=256)
    args = ap.parse_args()
    params = SynthParams(clips_per_task=args.clips_per_task, width=args.width, height=args.height)
    plans = plan_dataset(params)
    fps, per_clip, cpu_fps = [], [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            out = ShardDirs(
                *(Path(tmp) / n for n in ("epic", "annotations", "hands", "truth", "sheets"))
            )
            t0, c0 = time.perf_counter(), _cpu()
            s = record_shard(params, plans, out)
            dt, dc = time.perf_counter() - t0, _cpu() - c0
        fps.append(s["frames"] / dt)
        per_clip.append(dt / len(s["rows"]))
        cpu_fps.append(s["frames"] / dc)
    bare = [bare_render_fps(args.width, args.height) for _ in range(args.repeats)]
    print(
        f"videos {len(plans)}, clips {len(s['rows'])}, frames {s['frames']}, pickles {s['pickles']}"
    )
    print(
        f"frames rendered per second (all outputs), median of {args.repeats}: {statistics.median(fps):.1f}"
    )
    print(f"seconds per clip, median: {statistics.median(per_clip):.2f}")
    print(
        f"frames per CPU-second (user + sys, all threads; load-independent), median: {statistics.median(cpu_fps):.1f}"
    )
    print(
        f"load average during the run: {os.getloadavg()[0]:.1f} (wall-clock rates are only comparable on an idle machine)"
    )
    print(
        f"bare render {args.width}x{args.height}, frames per second, median: {statistics.median(bare):.1f}"
    )


if __name__ == "__main__":
    main()
