"""Benchmark: feature extraction images/s per backbone and input size on this CPU.

Run: .venv/bin/python benchmarks/features.py [--repeats 3]
Prints the median images/s of encode_images over a batch of random RGB images.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from palmcast.features import BackboneConfig, encode_images, load_backbone, packaged_mobilenet_v2


def bench(cfg: BackboneConfig, n: int, repeats: int) -> float:
    bb = load_backbone(cfg)
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 255, (240, 320, 3), dtype=np.uint8) for _ in range(n)]
    encode_images(bb, imgs[: cfg.batch_size])  # warm-up
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        encode_images(bb, imgs)
        rates.append(n / (time.perf_counter() - t0))
    return statistics.median(rates)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--images", type=int, default=64)
    args = ap.parse_args()
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}")
    weights = "packaged" if packaged_mobilenet_v2() else "none"
    for arch, w in (("mobilenet_v2", weights), ("resnet18", "none"), ("resnet50", "none")):
        for size in (128, 224):
            cfg = BackboneConfig(arch=arch, weights=w, input_size=(size, size), batch_size=16)
            print(f"{arch:13s} {size}x{size}: {bench(cfg, args.images, args.repeats):7.1f} images/s (median of {args.repeats})")


if __name__ == "__main__":
    main()
