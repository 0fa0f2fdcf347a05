"""Benchmark: feature extraction images/s end to end (JPEG decode included) and peak memory, on a device.

Run: .venv/bin/python benchmarks/features.py [--device auto|cpu|cuda|cuda:N] [--images 256]
                                             [--configs mobilenet_v2:224,resnet18:224] [--batch 32]
Writes ``--images`` JPEG frames of 456x256 (the paper profile's clip frames) to a
temporary folder, then for each arch:size reports, in the same run on the same device:
- end to end: `encode_paths` (decode, resize and normalise in threads ahead of the
  device, bf16 autocast on CUDA): the features stage's path, files to tokens;
- decode only: the same thread pool reading and preprocessing the files, no model
  (what decode can feed; end to end should be close to min(decode, compute));
- compute only: the backbone on one preprocessed batch already on the device;
- the baseline: decode in the main thread, then encode, batch after batch (the code
  before the thread pool).
Peak memory: torch.cuda.max_memory_allocated on a GPU (reset per config), the
process's max RSS so far on the CPU. Target on one H100-class GPU: 224x224 >= 2,000
images/s end to end.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from palmcast.features import (  # noqa: E402
    BackboneConfig,
    encode_images,
    encode_paths,
    load_backbone,
    packaged_mobilenet_v2,
    read_rgb,
)
from palmcast.features.extract import decode_workers, preprocess  # noqa: E402
from palmcast.runtime.device import configure, device_record, peak_memory_mib, resolve_device  # noqa: E402

TARGET_224 = 2000.0  # images/s end to end on one H100-class GPU (issue 17)


def write_frames(folder: Path, n: int) -> list[Path]:
    """n smooth random 456x256 JPEGs (quality 90, as video frames are): decode costs what a real frame costs."""
    rng = np.random.default_rng(0)
    paths = []
    for i in range(n):
        small = rng.integers(0, 255, (32, 57, 3), dtype=np.uint8)
        img = cv2.resize(small, (456, 256), interpolation=cv2.INTER_CUBIC)
        img = cv2.add(img, rng.integers(0, 24, img.shape, dtype=np.uint8))
        path = folder / f"{i:05d}.jpg"
        cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        paths.append(path)
    return paths


def _sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def timed(fn, repeats: int) -> float:
    """Median seconds of ``repeats`` calls after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench(cfg: BackboneConfig, paths: list[Path], dev: torch.device, repeats: int, workers: int) -> dict[str, float]:
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats(dev)
    bb = load_backbone(cfg, dev)
    n, bs = len(paths), cfg.batch_size
    batches = [paths[s : s + bs] for s in range(0, n, bs)]

    def end_to_end() -> None:
        encode_paths(bb, paths, workers=workers)

    def decode_only() -> None:
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(lambda b: preprocess([read_rgb(p) for p in b], cfg), batches))

    x = preprocess([read_rgb(p) for p in batches[0]], cfg).to(dev)

    @torch.inference_mode()
    def compute_only() -> None:
        ctx = torch.autocast(dev.type, dtype=torch.bfloat16) if bb.bf16 else torch.autocast(dev.type, enabled=False)
        with ctx:
            for _ in batches:
                bb.model.forward_tokens(x)
        _sync(dev)

    def sequential() -> None:
        for b in batches:
            encode_images(bb, [read_rgb(p) for p in b], workers=1)

    out = {name: n / timed(fn, repeats) for name, fn in
           (("end_to_end", end_to_end), ("decode", decode_only), ("compute", compute_only), ("baseline", sequential))}
    out["peak_mib"] = peak_memory_mib(dev)
    out["bf16"] = float(bb.bf16)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="auto")
    ap.add_argument("--images", type=int, default=256)
    ap.add_argument("--configs", default="mobilenet_v2:224,mobilenet_v2:128,resnet18:224,resnet50:224")
    ap.add_argument("--batch", type=int, default=32, help="features.batch_size (the pipeline's: 32)")
    ap.add_argument("--workers", type=int, default=None, help="decode threads (default: decode_workers(device))")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    dev = resolve_device(args.device, "--device")
    configure(dev)
    workers = args.workers or decode_workers(dev)
    rec = device_record(dev)
    print(f"device {rec['device']} ({rec.get('gpu', 'CPU')}), torch {rec['torch_version']}, CUDA {rec['cuda_version']}, "
          f"torch threads {torch.get_num_threads()}, decode threads {workers}, {args.images} JPEGs 456x256, "
          f"batch {args.batch}")
    with tempfile.TemporaryDirectory() as tmp:
        paths = write_frames(Path(tmp), args.images)
        for spec in args.configs.split(","):
            arch, size = spec.split(":")
            weights = "packaged" if arch == "mobilenet_v2" and packaged_mobilenet_v2() else "none"
            cfg = BackboneConfig(arch=arch, weights=weights, input_size=(int(size), int(size)), batch_size=args.batch)
            r = bench(cfg, paths, dev, args.repeats, workers)
            line = (f"{arch:13s} {size}x{size}{' bf16' if r['bf16'] else ''}: end to end {r['end_to_end']:8.1f} images/s; "
                    f"decode only {r['decode']:8.1f}, compute only {r['compute']:8.1f}; baseline (decode then encode) "
                    f"{r['baseline']:8.1f}, end to end / baseline {r['end_to_end'] / r['baseline']:.2f}x, "
                    f"/ min(decode, compute) {r['end_to_end'] / min(r['decode'], r['compute']):.2f}; "
                    f"peak {r['peak_mib']:.0f} MiB (median of {args.repeats})")
            if dev.type == "cuda" and size == "224":
                line += f"; target {TARGET_224:.0f}: {r['end_to_end'] / TARGET_224:.2f}x"
            print(line)


if __name__ == "__main__":
    main()
