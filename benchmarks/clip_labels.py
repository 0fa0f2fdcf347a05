"""Benchmark: clip decode throughput (seeking vs sequential) and FrankMocap import rate.

Run: ``.venv/bin/python benchmarks/clip_labels.py [--frames 1800] [--repeats 3]``.
Writes its fixtures to a temporary folder; prints medians over repeats.
"""

from __future__ import annotations

import argparse
import pickle
import statistics
import sys
import tempfile
import time
from pathlib import Path

import av
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from palmcast.data.clips import ClipConfig, clip_frames  # noqa: E402
from palmcast.data.video import AvVideoReader, Cv2VideoReader  # noqa: E402
from palmcast.hands import load_prediction  # noqa: E402
from tests.fixtures_epic import hand_prediction, mocap_dict, write_video  # noqa: E402


def median_time(fn, repeats: int) -> float:  # noqa: ANN001
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_decode(tmp: Path, n_frames: int, repeats: int) -> None:
    fps = 59.94
    path = tmp / "P01_01.MP4"
    write_video(path, n_frames, fps, "libx264", size=(456, 256), gop=250, bframes=3)
    def sequential() -> None:
        with av.open(str(path)) as c:
            for f in c.decode(video=0):
                f.to_ndarray(format="rgb24")

    def seek(reader_cls, clips: list) -> None:  # noqa: ANN001
        with reader_cls(path) as r:
            for c in clips:
                r.read(c)

    t_seq = median_time(sequential, repeats)
    print(f"video: {n_frames} frames 456x256 @59.94, x264 GOP 250 + B-frames")
    print(f"  sequential decode (PyAV, all frames): {n_frames / t_seq:8.0f} frames/s  ({t_seq:.3f} s)")
    for n_clips in (4, 20):
        rng = np.random.default_rng(0)
        starts = sorted(rng.integers(1, n_frames - int(2.1 * fps), size=n_clips).tolist())
        clips = [clip_frames(s, 60000 / 1001, ClipConfig()) for s in starts]
        _bench_seek(clips, seek, t_seq, repeats)


def _bench_seek(clips: list, seek, t_seq: float, repeats: int) -> None:  # noqa: ANN001
    n_clip_frames = sum(len(c) for c in clips)
    t_av = median_time(lambda: seek(AvVideoReader, clips), repeats)
    t_cv = median_time(lambda: seek(Cv2VideoReader, clips), repeats)
    print(f"  {len(clips)} clips x 7 frames:")
    print(f"  seeking, PyAV:  {n_clip_frames / t_av:8.0f} clip frames/s  ({t_av / len(clips) * 1e3:.1f} ms/clip)")
    print(f"  seeking, cv2:   {n_clip_frames / t_cv:8.0f} clip frames/s  ({t_cv / len(clips) * 1e3:.1f} ms/clip)")
    print(f"  wall-time ratio, sequential / seeking (PyAV) for these clips: {t_seq / t_av:.2f}x")


def bench_pickles(tmp: Path, n: int, repeats: int) -> None:
    rng = np.random.default_rng(1)
    paths = []
    for i in range(n):
        hand = hand_prediction((200.0, 120.0), 1.0, (0.0, 0.0), rng.normal(size=3) * 0.3)
        hand["img_cropped"] = rng.integers(0, 255, (224, 224, 3), dtype=np.uint8)  # real size, ~150 KB
        hand["faces"] = np.zeros((1538, 3), np.int64)
        p = tmp / f"{i:05d}_prediction_result.pkl"
        p.write_bytes(pickle.dumps(mocap_dict("x.jpg", hand, {}), protocol=4))
        paths.append(p)
    size_kb = np.mean([p.stat().st_size for p in paths]) / 1024

    def restricted() -> None:
        for p in paths:
            load_prediction(p)

    def plain() -> None:
        for p in paths:
            with p.open("rb") as f:
                pickle.load(f)

    t_r = median_time(restricted, repeats)
    t_p = median_time(plain, repeats)
    print(f"pickles: {n} files of {size_kb:.0f} KB")
    print(f"  restricted load + schema check: {n / t_r:8.0f} pickles/s")
    print(f"  plain pickle.load (unsafe):     {n / t_p:8.0f} pickles/s   (restricted/plain time {t_r / t_p:.2f}x)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=3600)
    ap.add_argument("--pickles", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        bench_decode(Path(d), args.frames, args.repeats)
        bench_pickles(Path(d), args.pickles, args.repeats)


if __name__ == "__main__":
    main()
