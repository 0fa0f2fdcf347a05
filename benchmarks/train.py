"""Benchmark: training samples/s and peak memory of the trajectory model, smoke and paper sizes, on a device.

Run: .venv/bin/python benchmarks/train.py [--device auto|cpu|cuda|cuda:N] [--sizes smoke,paper]
                                          [--steps 20] [--epochs 3] [--compile]
Each size is that pipeline.yaml profile's goal-conditioned model (``train.model``) on
MobileNetV2 tokens (1280 channels) of its ``features.input_size`` at stride 32: 4x7 for
smoke (128x224), 7x7 for paper (224x224). Batch: the profile's ``train.batch_size``.

Two figures per size, measured in the same run on the same device:
- ``train_model``: the pipeline's own loop (palmcast.forecast.train: DataLoader workers,
  pinned memory, bf16 autocast, TF32 and fused AdamW on CUDA), end to end over an
  in-memory float16 token set of ``steps`` batches per epoch; median epoch time of the
  epochs after the first (which warms up, and compiles with ``--compile``).
- the baseline: a bare float32 step (forward, backward, AdamW) on device-resident
  tensors, what the code did before it knew devices; median of ``steps`` steps.
``--determinism``: train the smoke-size model twice for two epochs with train_model and
compare the checkpoints' bytes (what ``palmcast verify --recompute 'train[uncond]'``
checks, on this device).
Peak memory: torch.cuda.max_memory_allocated on a GPU (reset per figure), the
process's max RSS so far on the CPU. Target on one H100-class GPU: paper size
>= 5,000 samples/s, within 16 GiB.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from palmcast.engine.resolve import resolve  # noqa: E402
from palmcast.engine.spec import load_spec  # noqa: E402
from palmcast.forecast.checkpoint import checkpoint_dict  # noqa: E402
from palmcast.forecast.model import ModelConfig, TrajectoryModel  # noqa: E402
from palmcast.forecast.train import Dataset, TrainConfig, train_model  # noqa: E402
from palmcast.runtime.device import configure, device_record, peak_memory_mib, resolve_device  # noqa: E402

TARGET_PAPER = 5000.0  # samples/s on one H100-class GPU (issue 17)


def profile_model(profile: str) -> tuple[ModelConfig, int]:
    """The goal model a profile trains (so the benchmark follows pipeline.yaml) and its batch size."""
    plan = resolve(load_spec(REPO / "pipeline.yaml", None), profile)
    train = plan.instances["train[goal]"].params
    h, w = plan.instances["features"].params["input_size"]
    tokens = math.ceil(h / 32) * math.ceil(w / 32)
    cfg = ModelConfig(token_dim=1280, num_tokens=tokens, **{**train["model"], "goal": True})
    return cfg, int(train["train"]["batch_size"])


def _sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def _reset_peak(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats(dev)


def bench_baseline(cfg: ModelConfig, batch: int, steps: int, dev: torch.device) -> tuple[float, float]:
    """Samples/s of a bare float32 training step on device-resident tensors, and peak MiB."""
    _reset_peak(dev)
    torch.manual_seed(0)
    model = TrajectoryModel(cfg).to(dev)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    f = torch.randn(batch, cfg.num_tokens, cfg.token_dim, device=dev)
    u = torch.randn(batch, cfg.horizon, cfg.pose_dim, device=dev)
    mask = torch.ones(batch, cfg.horizon, dtype=torch.bool, device=dev)
    times = []
    for i in range(steps + 1):
        _sync(dev)
        t0 = time.perf_counter()
        loss = model(f, f, u, mask)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        _sync(dev)
        if i:  # the first step warms up
            times.append(time.perf_counter() - t0)
    return batch / statistics.median(times), peak_memory_mib(dev)


def token_set(cfg: ModelConfig, n: int) -> Dataset:
    """n clips of random float16 tokens (first and goal) with valid labels, as load_study gives them."""
    rng = np.random.default_rng(0)
    first = rng.standard_normal((n, cfg.num_tokens, cfg.token_dim), dtype=np.float32).astype(np.float16)
    goal = rng.standard_normal((n, cfg.num_tokens, cfg.token_dim), dtype=np.float32).astype(np.float16)
    h1 = np.column_stack([rng.uniform(0.2, 0.8, (n, 2)), rng.uniform(0.2, 0.5, n), np.zeros((n, 5))])
    deltas = rng.normal(0, 0.02, (n, cfg.horizon - 1, cfg.pose_dim))
    return Dataset(first, goal, h1, deltas, np.ones((n, cfg.horizon), bool), np.arange(n))


def bench_train_model(cfg: ModelConfig, batch: int, steps: int, epochs: int, dev: torch.device,
                      compile_model: bool) -> tuple[float, float, float]:
    """(samples/s after the first epoch, first epoch's seconds, peak MiB) of train_model end to end."""
    ds = token_set(cfg, batch * steps)
    stamps: list[float] = []
    _reset_peak(dev)
    t0 = time.perf_counter()
    train_model(cfg, TrainConfig(epochs=epochs, batch_size=batch, lr=1e-4, threads=torch.get_num_threads()), ds,
                log=lambda _line: (_sync(dev), stamps.append(time.perf_counter())), device=dev,
                compile=compile_model)
    per_epoch = np.diff([t0, *stamps])
    rate = batch * steps / statistics.median(per_epoch[1:]) if len(per_epoch) > 1 else float("nan")
    return rate, float(per_epoch[0]), peak_memory_mib(dev)


def determinism(dev: torch.device, steps: int) -> bool:
    """Two identical train_model runs of the smoke-size model on ``dev``: byte-identical checkpoints?"""
    cfg, batch = profile_model("smoke")
    ds = token_set(cfg, batch * steps)
    digests = []
    for _ in range(2):
        model, _hist = train_model(cfg, TrainConfig(epochs=2, batch_size=batch, lr=1e-3, threads=torch.get_num_threads()),
                                   ds, device=dev)
        buf = io.BytesIO()
        torch.save(checkpoint_dict(model), buf)
        digests.append(hashlib.sha256(buf.getvalue()).hexdigest())
    print(f"determinism: two runs of train_model on {dev}: checkpoints {'byte-identical' if digests[0] == digests[1] else 'DIFFER'} "
          f"({digests[0][:12]} / {digests[1][:12]})")
    return digests[0] == digests[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="auto")
    ap.add_argument("--sizes", default="smoke,paper")
    ap.add_argument("--steps", type=int, default=20, help="batches per epoch (and baseline steps)")
    ap.add_argument("--epochs", type=int, default=3, help="train_model epochs; the first warms up")
    ap.add_argument("--compile", action="store_true", help="train_model with torch.compile")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    ap.add_argument("--determinism", action="store_true", help="also check two runs give the same checkpoint")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    dev = resolve_device(args.device, "--device")
    configure(dev)
    rec = device_record(dev)
    print(f"device {rec['device']} ({rec.get('gpu', 'CPU')}), torch {rec['torch_version']}, CUDA {rec['cuda_version']}, "
          f"threads {torch.get_num_threads()}, compile {args.compile}")
    for name in args.sizes.split(","):
        cfg, batch = profile_model(name)
        base, base_peak = bench_baseline(cfg, batch, args.steps, dev)
        rate, warm, peak = bench_train_model(cfg, batch, args.steps, args.epochs, dev, args.compile)
        n = TrajectoryModel(cfg).num_parameters()
        print(f"{name:5s}: d_model {cfg.d_model}, {cfg.n_enc_layers}+{cfg.n_dec_layers} layers, {n / 1e6:.2f} M params, "
              f"{cfg.num_tokens} tokens, batch {batch}")
        print(f"  train_model end to end: {rate:9.1f} samples/s (median of {args.epochs - 1} epochs of {args.steps} "
              f"steps; first epoch {warm:.1f} s), peak {peak:.0f} MiB")
        print(f"  baseline float32 step:  {base:9.1f} samples/s (median of {args.steps} steps), peak {base_peak:.0f} MiB; "
              f"train_model / baseline {rate / base:.2f}x")
        if name == "paper" and dev.type == "cuda":
            print(f"  target {TARGET_PAPER:.0f} samples/s: {rate / TARGET_PAPER:.2f}x; fits in 16 GiB: "
                  f"{'yes' if peak < 16 * 1024 else 'NO'} ({peak / 1024:.1f} GiB)")
    if args.determinism:
        determinism(dev, args.steps)


if __name__ == "__main__":
    main()
