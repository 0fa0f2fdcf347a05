"""Benchmark: training samples/s and peak memory of the trajectory model, smoke and paper sizes.

Run: .venv/bin/python benchmarks/train.py [--steps 5] [--device cpu|cuda]
Tokens are MobileNetV2 at 128x128 (16 x 1280) for smoke, 7x7 x 1280 (224x224) for paper.
Peak memory: process max RSS on CPU, torch.cuda.max_memory_allocated on a GPU.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time

import torch

from palmcast.model import ModelConfig, TrajectoryModel

SIZES = {
    "smoke": (ModelConfig(token_dim=1280, num_tokens=16, d_model=128, n_heads=4, n_enc_layers=2, n_dec_layers=2,
                          goal=True), 64),
    "paper": (ModelConfig(token_dim=1280, num_tokens=49, d_model=512, n_heads=8, n_enc_layers=3, n_dec_layers=3,
                          dropout=0.1, latent_dim=32, cvae_hidden=512, goal=True), 64),
}


def bench(cfg: ModelConfig, batch: int, steps: int, device: str) -> tuple[float, float, int]:
    torch.manual_seed(0)
    model = TrajectoryModel(cfg).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    f = torch.randn(batch, cfg.num_tokens, cfg.token_dim, device=device)
    u = torch.randn(batch, cfg.horizon, cfg.pose_dim, device=device)
    mask = torch.ones(batch, cfg.horizon, dtype=torch.bool, device=device)
    times = []
    for i in range(steps + 1):
        if device == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        loss = model(f, f, u, mask)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        if device == "cuda":
            torch.cuda.synchronize()
        if i:  # the first step warms up
            times.append(time.perf_counter() - t0)
    step = statistics.median(times)
    if device == "cuda":
        peak = torch.cuda.max_memory_allocated() / 2**20
    else:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return batch / step, peak, model.num_parameters()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="smoke,paper")
    args = ap.parse_args()
    print(f"torch {torch.__version__}, device {args.device}, threads {torch.get_num_threads()}")
    for name in args.sizes.split(","):
        cfg, batch = SIZES[name]
        rate, peak, n = bench(cfg, batch, args.steps, args.device)
        print(f"{name:5s}: d_model {cfg.d_model}, {cfg.n_enc_layers}+{cfg.n_dec_layers} layers, {n / 1e6:.2f} M params, "
              f"batch {batch}: {rate:8.1f} samples/s ({batch / rate:.3f} s/step, median of {args.steps}), "
              f"peak memory {peak:.0f} MiB")


if __name__ == "__main__":
    main()
