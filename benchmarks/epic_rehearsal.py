"""Benchmark: the paper profile rehearsed at full scale on a download without the videos.

Run: ``.venv/bin/python benchmarks/epic_rehearsal.py [--out /tmp/palmcast-rehearsal] [--repeats 5]
[--video-bytes-per-s 2e6] [--label-clips 0]``. Writes (once) a full-scale EPIC-100 download
(benchmarks/epic_download.py) and a copy of this project whose ``data/`` links to it, then prints:

- the clip stage's planning over all 90k segments (read, filter, windows, hand-frame lists),
  median of ``--repeats``, against a plain ``csv`` read of the same files (baseline);
- the frames FrankMocap must run on for the paper profile's filters;
- labels over the pickles of every selected clip (egomotion off: no frames are decoded),
  pickles/s, against plain ``pickle.load`` of a sample of the same files (baseline);
- ``palmcast status --profile paper``: cold (hashing the download) and warm (median, wall and
  CPU seconds), against ``palmcast status --profile paper clip`` (same start-up and plan, without
  the 145k files of ``data/frankmocap``) and ``python -c pass``, interleaved (baselines). ``--status-only`` skips the planning and labels
  figures (it still plans once, to know which pickles to write).

The warm status is timed with its stat calls on every core (default) and in one process
(``PALMCAST_STAT_WORKERS=1``), interleaved.

Targets (issue 16): warm status <= 0.5 s; planning <= 10 s.
"""

from __future__ import annotations

import argparse
import csv
import os
import pickle
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import yaml  # noqa: E402

from benchmarks.epic_download import write_annotations, write_pickles, write_sparse_videos  # noqa: E402
from palmcast.data.clips import ClipConfig, SegmentCounts, hand_frames, plan_clips  # noqa: E402
from palmcast.data.epic import (  # noqa: E402
    SPLIT_FILES,
    VIDEO_INFO_FILE,
    count_rows,
    read_annotations,
    read_video_info,
)
from palmcast.hands import LabelConfig, label_clips  # noqa: E402


def median_time(fn, repeats: int) -> tuple[float, object]:  # noqa: ANN001
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def paper_clip_config() -> ClipConfig:
    spec = yaml.safe_load((REPO / "pipeline.yaml").read_text())
    params = dict(spec["profiles"]["common"]["params"]["clip"]) | spec["profiles"]["paper"]["params"]["clip"]
    return ClipConfig.from_params(params)


def plan(ann: Path, cfg: ClipConfig) -> tuple[list, dict[str, list[int]], SegmentCounts]:
    """What the clip stage does before decoding anything."""
    segments = read_annotations(ann, cfg.splits)
    counts = SegmentCounts(not_in_splits=sum(count_rows(ann / f) for s, f in SPLIT_FILES.items() if s not in cfg.splits))
    plans, _ = plan_clips(segments, read_video_info(ann / VIDEO_INFO_FILE), cfg, counts)
    lists: dict[str, set[int]] = {}
    for p in plans:
        lists.setdefault(p.segment.video_id, set()).update(hand_frames(p.frame_numbers, cfg.hand_margin, p.info.num_frames))
    return plans, {v: sorted(f) for v, f in lists.items()}, counts


def raw_csv(ann: Path) -> int:
    n = 0
    for f in SPLIT_FILES.values():
        with (ann / f).open(newline="") as fh:
            n += sum(1 for _ in csv.reader(fh))
    return n


def index_rows(plans: list) -> list[dict[str, str]]:
    """The index rows the clip stage would write (frames are never read with egomotion off)."""
    return [{"clip_id": p.clip_id, "video_id": p.segment.video_id, "frame_numbers": ";".join(map(str, p.frame_numbers)),
             "frames": "", "width": str(p.info.width), "height": str(p.info.height)} for p in plans]


def project_copy(out: Path) -> Path:
    """This project's tracked files, with data/epic, data/epic-annotations, data/frankmocap linked."""
    proj = out / "project"
    if proj.exists():
        shutil.rmtree(proj)
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    for rel in files:
        if (REPO / rel).is_file():
            (proj / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / rel, proj / rel)
    for name, target in (("epic", "epic"), ("epic-annotations", "annotations"), ("frankmocap", "frankmocap")):
        os.symlink(out / target, proj / "data" / name)
    return proj


def cli_time(proj: Path, *args: str, python: list[str] | None = None, **extra_env: str) -> tuple[float, float]:
    """(wall s, CPU s = user + sys) of one ``palmcast ARGS`` (or ``python PYTHON``) in ``proj``."""
    import resource

    env = dict(os.environ, PYTHONPATH=str(proj), **extra_env)
    # as installed software runs: byte-code caches written and used (an environment that sets this
    # variable would otherwise recompile the engine's modules on every call, 60 ms of each status)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    cmd = [sys.executable, *(python or ["-m", "palmcast.engine", "-C", str(proj), *args])]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=proj)
    dt = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"palmcast {' '.join(args)} failed: {proc.stderr.strip()}")
    return dt, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/palmcast-rehearsal"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--video-bytes-per-s", type=float, default=2.0e6, help="sparse MP4 bytes per second of video")
    ap.add_argument("--label-clips", type=int, default=0, help="label only the first N clips (0: all)")
    ap.add_argument("--status-only", action="store_true",
                    help="plan once, write what is missing and time only `palmcast status` (no planning or labels figures)")
    args = ap.parse_args()
    out, ann = args.out, args.out / "annotations"
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if not (ann / VIDEO_INFO_FILE).is_file():
        t0 = time.perf_counter()
        videos = write_annotations(ann)
        claimed = write_sparse_videos(out / "epic", videos, args.video_bytes_per_s)
        print(f"generated {len(videos)} videos ({claimed / 1e9:.0f} GB claimed, sparse) and "
              f"{sum(count_rows(ann / f) for f in SPLIT_FILES.values())} segments in {time.perf_counter() - t0:.1f} s")
    cfg = paper_clip_config()
    if args.status_only:
        _, lists, _ = plan(ann, cfg)
        write_pickles(out / "frankmocap", lists)
        status_figures(out, args.repeats)
        return

    c0 = time.process_time()
    t_plan, (plans, lists, counts) = median_time(lambda: plan(ann, cfg), args.repeats)
    cpu_plan = (time.process_time() - c0) / args.repeats
    t_csv, n_rows = median_time(lambda: raw_csv(ann), args.repeats)
    frames = sum(len(v) for v in lists.values())
    print(f"clip planning, {n_rows - 3} rows: {t_plan:.2f} s median wall, {cpu_plan:.2f} s CPU (target <= 10 s); "
          f"plain csv read {t_csv:.2f} s (planning / csv {t_plan / t_csv:.1f}x)")
    print(f"  segments {counts.as_dict()} -> {len(plans)} clips over {len(lists)} videos")
    print(f"  FrankMocap frames for the paper profile (T={cfg.T}, hand_margin={cfg.hand_margin}): {frames} "
          f"({frames / len(plans):.1f} per clip)")

    hands = out / "frankmocap"
    t0 = time.perf_counter()
    n_files = write_pickles(hands, lists)
    print(f"pickles: {n_files} files (hard links to real-size upstream-style pickles) in {time.perf_counter() - t0:.1f} s")
    rows = index_rows(plans)[: args.label_clips or None]
    t0, c0 = time.perf_counter(), time.process_time()
    labels = label_clips(rows, hands, out, LabelConfig(hand="auto", egomotion=False, search_frames=cfg.hand_margin))
    t_lab, cpu_lab = time.perf_counter() - t0, time.process_time() - c0
    sample = sorted((hands / rows[0]["video_id"] / "mocap").iterdir())[:500]
    t_plain, _ = median_time(lambda: [pickle.loads(p.read_bytes()) for p in sample], 3)
    print(f"labels over {len(rows)} clips: {labels.frames} sampled pickles in {t_lab:.1f} s wall ({cpu_lab:.1f} s CPU) = "
          f"{labels.frames / t_lab:.0f} pickles/s wall, {labels.frames / cpu_lab:.0f} per CPU-s "
          f"({len(labels.rows)} kept); plain pickle.load "
          f"{len(sample) / t_plain:.0f} pickles/s (labels / plain time per pickle "
          f"{(t_lab / labels.frames) / (t_plain / len(sample)):.1f}x)")

    status_figures(out, args.repeats)


def status_figures(out: Path, repeats: int) -> None:
    """Cold and warm ``status --profile paper``, with ``status --profile paper clip`` (the same
    start-up and plan, without hashing ``data/frankmocap``) and ``python -c pass`` as baselines."""
    proj = project_copy(out)
    t_cold, c_cold = cli_time(proj, "status", "--profile", "paper")
    warm, serial, clip, bare = [], [], [], []
    for _ in range(repeats):  # interleaved, so a change of load hits all four alike
        bare.append(cli_time(proj, python=["-c", "pass"]))
        clip.append(cli_time(proj, "status", "--profile", "paper", "clip"))
        warm.append(cli_time(proj, "status", "--profile", "paper"))
        serial.append(cli_time(proj, "status", "--profile", "paper", PALMCAST_STAT_WORKERS="1"))
    (t_warm, c_warm), (t_serial, c_serial), (t_clip, c_clip), (t_bare, c_bare) = (
        (statistics.median(w for w, _ in xs), statistics.median(c for _, c in xs)) for xs in (warm, serial, clip, bare))
    print(f"palmcast status --profile paper: cold {t_cold:.2f} s ({c_cold:.2f} CPU-s), warm {t_warm:.3f} s median, "
          f"{c_warm:.3f} CPU-s (target <= 0.5 s: {'met' if t_warm <= 0.5 else 'MISSED'}); "
          f"status of clip alone (no data/frankmocap) {t_clip:.3f} s / {c_clip:.3f} CPU-s "
          f"(the 145k-file input costs {t_warm - t_clip:.3f} s, {c_warm - c_clip:.3f} CPU-s); "
          f"python -c pass {t_bare:.3f} s / {c_bare:.3f} CPU-s (status / bare {t_warm / t_bare:.1f}x); "
          f"the same status stat-ing in one process (PALMCAST_STAT_WORKERS=1) {t_serial:.3f} s / {c_serial:.3f} CPU-s "
          f"(parallel / one process {t_warm / t_serial:.2f}x)")
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
