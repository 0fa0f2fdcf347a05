"""Frozen, batched encoding of images into spatial feature tokens.

An image (H, W, 3) uint8 RGB is fitted into ``input_size`` with its aspect kept
(:func:`fit_image`: ``fit: pad`` letterboxes with the mean colour, ``crop`` cuts the
centre; never stretched), the one preprocessing of clip frames and robot images alike,
normalised with the
ImageNet mean/std and passed through the backbone's convolutional trunk; the
stride-32 map (C, h, w) is optionally average-pooled to ``grid x grid`` and read
out row-major as L = h*w tokens of C channels. Tokens are returned as float16,
the precision they are stored in, so that deployment sees exactly what training saw.

Devices: a backbone lives on one device (`load_backbone(..., device=)`). Images are
decoded, resized and normalised by a pool of threads (OpenCV and numpy release the
GIL) a few batches ahead of the device, pinned for an asynchronous copy on CUDA, and
encoded channels-last; on CUDA under bf16 autocast where the arch allows it
(``BF16_ARCHS``). On the CPU the same functions run in the same order, one thread
ahead, so CPU tokens do not depend on the threads.
"""

from __future__ import annotations

import json
import os
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import AbstractContextManager, nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn

from palmcast.config import strict_from_dict
from palmcast.features.backbones import ARCHS, build_backbone, load_weights
from palmcast.features.errors import FeaturesError
from palmcast.features.weights import resolve_weights
from palmcast.features.world_net import WorldNet
from palmcast.features.world_net import map_width as len_maps
from palmcast.runtime.device import fits_in_memory, resolve_device

WORLD_ARCH = "world_mobilenet_v2"  # pretrained on this world's renders (palmcast.pretrain): weights are a file
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
# convolutions, BatchNorm and ReLU(6) only: under bf16 autocast their tokens stay close to float32's
# (tests/model/test_device.py measures it with the CPU's bf16 autocast)
BF16_ARCHS = ("resnet18", "resnet50", "mobilenet_v2", "world_mobilenet_v2")
FITS = ("pad", "crop")


@dataclass
class BackboneConfig:
    """How images become tokens. ``weights``: 'packaged', 'none' or a local .pth path."""

    arch: str = "mobilenet_v2"
    weights: str = "packaged"
    input_size: tuple[int, int] = (128, 128)  # (H, W)
    grid: int | None = None  # pool the feature map to grid x grid tokens; None keeps it
    seed: int = 0  # initialisation when weights is 'none'
    batch_size: int = 32
    weights_sha256: str | None = None  # when set, the checkpoint must have this digest
    fit: str = "pad"  # pad | crop: how an image of another aspect fits input_size (never stretched)
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.arch not in (*ARCHS, WORLD_ARCH):
            raise FeaturesError(f"backbone arch {self.arch!r} unknown; valid: {', '.join((*ARCHS, WORLD_ARCH))}")
        if self.arch == WORLD_ARCH and self.weights in ("packaged", "none", None):
            raise FeaturesError(f"backbone arch {WORLD_ARCH}: weights must be its pretrain checkpoint file, "
                                f"not {self.weights!r} (features.backbone: world with the pretrain stage's input)")
        size = tuple(int(v) for v in self.input_size)
        if len(size) != 2 or min(size) < 32:
            raise FeaturesError(f"input_size {self.input_size!r} invalid; give [H, W], each >= 32")
        self.input_size = size  # type: ignore[assignment]
        if self.grid is not None and int(self.grid) < 1:
            raise FeaturesError(f"grid {self.grid!r} invalid; give a positive int or null")
        if self.fit not in FITS:
            raise FeaturesError(f"fit {self.fit!r} invalid; valid: {', '.join(FITS)}")
        if int(self.batch_size) < 1:
            raise FeaturesError(f"batch_size {self.batch_size!r} invalid; give a positive int")
        self.mean = tuple(float(v) for v in self.mean)  # type: ignore[assignment]
        self.std = tuple(float(v) for v in self.std)  # type: ignore[assignment]

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BackboneConfig:
        return strict_from_dict(cls, d, FeaturesError, "backbone keys")


@dataclass
class Backbone:
    """A frozen backbone and the description needed to reproduce its encoding."""

    model: nn.Module
    config: BackboneConfig
    pretrained: bool
    weights_path: str | None
    weights_sha256: str | None
    channels: int
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    bf16: bool = False  # bf16 autocast (CUDA only)

    @torch.inference_mode()
    def token_grid(self) -> list[int]:
        """(rows, cols) of the token grid, row-major over the image: the model's start cells."""
        if self.config.grid is not None:
            return [int(self.config.grid)] * 2
        h, w = self.config.input_size
        return list(self.model.forward_tokens(torch.zeros(1, 3, h, w, device=self.device)).shape[2:])

    def describe(self, num_tokens: int | None = None) -> dict[str, Any]:
        """The backbone.json record: enough to encode new images the same way."""
        cfg = asdict(self.config)
        cfg["input_size"] = list(self.config.input_size)
        cfg["weights_sha256"] = self.weights_sha256
        world = self.config.arch == WORLD_ARCH
        if world:  # the checkpoint travels beside backbone.json (load_backbone resolves it there)
            cfg["weights"] = Path(str(self.config.weights)).name
        return {
            "config": cfg,
            "pretrained": self.pretrained,
            "weights_file": Path(self.weights_path).name if self.weights_path else None,
            "weights_sha256": self.weights_sha256,
            "channels": self.channels,
            "num_tokens": num_tokens,
            "grid": self.token_grid(),
            "dtype": "float16",
            **({"map_channels": [self.model.out_channels - len_maps(), self.model.out_channels]} if world else {}),
            "note": "pretrained on this world's renders (stage pretrain), frozen" if world
            else "ImageNet-pretrained features" if self.pretrained
            else "features are NOT pretrained: fixed-seed random initialisation",
        }


def load_backbone(cfg: BackboneConfig | dict[str, Any] | str | Path, device: str | torch.device = "cpu",
                  bf16: bool = True) -> Backbone:
    """Build a frozen backbone from a config, its dict, or a ``backbone.json`` path, on ``device``.

    ``device``: auto, cpu, cuda or cuda:N (`palmcast.runtime.device`); ``bf16``: on CUDA, encode
    under bf16 autocast when the arch is in BF16_ARCHS (ignored on the CPU).
    """
    dev = device if isinstance(device, torch.device) else resolve_device(device, "features.device")
    if isinstance(cfg, (str, Path)):
        path = Path(cfg)
        try:
            record = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise FeaturesError(f"{path}: cannot read backbone.json ({exc})") from exc
        cfg = record["config"] if "config" in record else record
        weights = cfg.get("weights")
        if isinstance(weights, str) and weights not in ("packaged", "none") and not Path(weights).is_absolute():
            cfg = {**cfg, "weights": str(path.parent / weights)}  # a checkpoint kept beside its backbone.json
    if isinstance(cfg, dict):
        cfg = BackboneConfig.from_dict(cfg)
    path, digest = resolve_weights(cfg.weights)
    if cfg.weights_sha256 is not None and digest != cfg.weights_sha256:
        raise FeaturesError(
            f"{path}: SHA-256 {str(digest)[:16]}... differs from the recorded {cfg.weights_sha256[:16]}...; "
            "these are not the weights the features were made with"
        )
    model = WorldNet() if cfg.arch == WORLD_ARCH else build_backbone(cfg.arch, seed=cfg.seed)
    if path is not None:
        load_weights(model, path)
    model.eval().requires_grad_(False)
    model = model.to(dev, memory_format=torch.channels_last)
    return Backbone(model, cfg, path is not None, str(path) if path else None, digest, int(model.out_channels),
                    dev, bool(bf16) and dev.type == "cuda" and cfg.arch in BF16_ARCHS)


def fit_image(img: np.ndarray, size: tuple[int, int], fit: str = "pad",
              fill: Sequence[float] = IMAGENET_MEAN) -> np.ndarray:
    """(H, W, 3) uint8 -> (h, w, 3) uint8 at ``size`` = (h, w), one scale for both axes.

    ``pad``: the whole image, centred, the border filled with ``fill`` (0..1; the mean colour
    normalises to zero); ``crop``: the image covers ``size`` and its centre is kept."""
    h, w = size
    ih, iw = img.shape[:2]
    scale = min(h / ih, w / iw) if fit == "pad" else max(h / ih, w / iw)
    nh, nw = max(1, round(ih * scale)), max(1, round(iw * scale))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    resized = cv2.resize(img, (nw, nh), interpolation=interp) if (nh, nw) != (ih, iw) else img
    if fit == "crop":
        top, left = (nh - h) // 2, (nw - w) // 2
        return np.ascontiguousarray(resized[top : top + h, left : left + w])
    out = np.empty((h, w, 3), np.uint8)
    out[:] = np.round(np.asarray(fill, float) * 255).astype(np.uint8)
    top, left = (h - nh) // 2, (w - nw) // 2
    out[top : top + nh, left : left + nw] = resized
    return out


def preprocess(images: Sequence[np.ndarray], cfg: BackboneConfig) -> torch.Tensor:
    """List of (H, W, 3) uint8 RGB -> (B, 3, h, w) float32 normalised, channels_last."""
    h, w = cfg.input_size
    out = np.empty((len(images), h, w, 3), np.float32)
    for i, img in enumerate(images):
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise FeaturesError(f"image {i}: expected (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
        out[i] = fit_image(img, (h, w), cfg.fit, cfg.mean)
    out = (out / 255.0 - np.asarray(cfg.mean, np.float32)) / np.asarray(cfg.std, np.float32)
    x = torch.from_numpy(out).permute(0, 3, 1, 2)  # (B, 3, h, w), a channels_last view
    return x


def decode_workers(device: torch.device) -> int:
    """Threads that decode and resize ahead of the device: one beside the CPU's own compute, else up to 16."""
    if device.type != "cuda":
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(16, cores))


def _autocast(backbone: Backbone) -> AbstractContextManager[Any]:
    # load_backbone sets bf16 on CUDA only; the CPU's bf16 autocast serves the test of BF16_ARCHS
    return torch.autocast(backbone.device.type, dtype=torch.bfloat16) if backbone.bf16 else nullcontext()


@torch.inference_mode()
def _tokens(backbone: Backbone, x: torch.Tensor) -> np.ndarray:
    """One preprocessed batch (B, 3, h, w), channels_last -> tokens (B, L, C) float16, on the backbone's device."""
    cfg = backbone.config
    x = x.to(backbone.device, non_blocking=x.is_pinned())  # strides kept: still channels_last
    with _autocast(backbone):
        fmap = backbone.model.forward_tokens(x)  # (B, C, h, w)
        if cfg.grid is not None:
            fmap = nn.functional.adaptive_avg_pool2d(fmap, cfg.grid)  # (B, C, g, g)
    tokens = fmap.flatten(2).transpose(1, 2)  # (B, L, C)
    return tokens.float().cpu().numpy().astype(np.float16)


def _encode_batches(backbone: Backbone, prepare: Callable[[int], torch.Tensor], count: int,
                    workers: int | None, progress: Callable[..., Iterable[Any]] | None) -> list[np.ndarray]:
    """Tokens of batches 0 .. count-1, in order; ``prepare(b)`` (decode, resize, normalise) runs in threads ahead."""
    workers = decode_workers(backbone.device) if workers is None else max(1, int(workers))
    cuda = backbone.device.type == "cuda"

    def ready(b: int) -> torch.Tensor:
        x = prepare(b)  # (B, 3, h, w), a channels_last view of (B, h, w, 3)
        return x.permute(0, 2, 3, 1).pin_memory().permute(0, 3, 1, 2) if cuda else x

    pool = ThreadPoolExecutor(workers, thread_name_prefix="palmcast-decode")
    ahead = min(count, 2 * workers)  # batches decoded ahead: bounded memory, the device never waits on one thread
    pending: deque[Future[torch.Tensor]] = deque(pool.submit(ready, b) for b in range(ahead))
    chunks = []
    try:
        it = progress(range(count), count, "features") if progress else range(count)
        with fits_in_memory(backbone.device, "features.batch_size", backbone.config.batch_size):
            for b in it:
                x = pending.popleft().result()
                if b + ahead < count:
                    pending.append(pool.submit(ready, b + ahead))
                chunks.append(_tokens(backbone, x))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return chunks


def encode_images(backbone: Backbone, images: Sequence[np.ndarray], workers: int | None = None) -> np.ndarray:
    """Encode RGB uint8 images into tokens: (N, L, C) float16, L = h*w row-major."""
    bs = backbone.config.batch_size
    chunks = _encode_batches(backbone, lambda b: preprocess(images[b * bs : (b + 1) * bs], backbone.config),
                             -(-len(images) // bs), workers, None)
    if not chunks:
        return np.zeros((0, 0, backbone.channels), np.float16)
    return np.ascontiguousarray(np.concatenate(chunks, 0))


def read_rgb(path: Path) -> np.ndarray:
    """A PNG/JPEG frame as (H, W, 3) uint8 RGB."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FeaturesError(f"{path}: cannot read image (missing or not an image)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def encode_loaded(
    backbone: Backbone,
    load: Callable[[int], np.ndarray],
    n: int,
    progress: Callable[[Iterable[Any], int, str], Iterable[Any]] | None = None,
    workers: int | None = None,
) -> np.ndarray:
    """Encode images ``load(0) .. load(n - 1)`` batch by batch (bounded memory): (n, L, C) float16.

    ``load`` runs in ``workers`` threads (None: `decode_workers`), so it must be
    thread-safe; the tokens come back in index order.
    """
    bs = backbone.config.batch_size

    def prepare(b: int) -> torch.Tensor:
        return preprocess([load(j) for j in range(b * bs, min((b + 1) * bs, n))], backbone.config)

    chunks = _encode_batches(backbone, prepare, -(-n // bs), workers, progress)
    if not chunks:
        raise FeaturesError("no images to encode")
    return np.concatenate(chunks, 0)


def encode_paths(
    backbone: Backbone,
    paths: Sequence[Path],
    progress: Callable[[Iterable[Any], int, str], Iterable[Any]] | None = None,
    workers: int | None = None,
) -> np.ndarray:
    """Encode image files batch by batch (bounded memory): (N, L, C) float16."""
    return encode_loaded(backbone, lambda i: read_rgb(paths[i]), len(paths), progress, workers)

