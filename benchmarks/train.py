"""Benchmark: training samples/s and peak memory of the trajectory model, smoke and paper sizes.

Run: .venv/bin/python benchmarks/train.py [--steps 5] [--device cpu|cuda] [--sizes smoke,paper]
Each size is that pipeline.yaml profile's goal-conditioned model (``train.model``) on
MobileNetV2 tokens (1280 channels) of its ``features.input_size`` at stride 32: 4x7 for
smoke (128x224), 7x7 for paper (224x224). Batch: the profile's ``train.batch_size``.
Peak memory: process max RSS on CPU, torch.cuda.max_memory_allocated on a GPU.
"""

from __future__ import annotations

import argparse
import math
import resource
import statistics
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from palmcast.engine.resolve import resolve  # noqa: E402
from palmcast.engine.spec import load_spec  # noqa: E402
from palmcast.forecast.model import ModelConfig, TrajectoryModel  # noqa: E402


def profile_model(profile: str) -> tuple[ModelConfig, int]:
    """The goal model a profile trains (so the benchmark follows pipeline.yaml) and its batch size."""
    plan = resolve(load_spec(REPO / "pipeline.yaml", None), profile)
    train = plan.instances["train[goal]"].params
    h, w = plan.instances["features"].params["input_size"]
    tokens = math.ceil(h / 32) * math.ceil(w / 32)
    cfg = ModelConfig(token_dim=1280, num_tokens=tokens, **{**train["model"], "goal": True})
    return cfg, int(train["train"]["batch_size"])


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
        cfg, batch = profile_model(name)
        rate, peak, n = bench(cfg, batch, args.steps, args.device)
        print(f"{name:5s}: d_model {cfg.d_model}, {cfg.n_enc_layers}+{cfg.n_dec_layers} layers, {n / 1e6:.2f} M params, "
              f"batch {batch}: {rate:8.1f} samples/s ({batch / rate:.3f} s/step, median of {args.steps}), "
              f"peak memory {peak:.0f} MiB")


if __name__ == "__main__":
    main()
