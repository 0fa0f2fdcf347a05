"""checkpoint.pt: a trajectory model's weights and config, in plain types and tensors (weights_only-loadable)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from palmcast.forecast.model import ModelConfig, ModelError, TrajectoryModel

CHECKPOINT_FORMAT = "palmcast.model/1"  # a format name, not a module path: older checkpoints stay readable


def checkpoint_dict(model: TrajectoryModel) -> dict[str, Any]:
    """What checkpoint.pt holds: plain types and tensors only, so weights_only=True loads it.

    Tensors are saved from the CPU whatever device the model is on, so a checkpoint's
    bytes name no device and it loads anywhere.
    """
    state = model.state_dict()
    for name, tensor in state.items():  # in place: the state dict's type and metadata stay as saved
        state[name] = tensor.cpu()
    return {"format": CHECKPOINT_FORMAT, "config": asdict(model.cfg), "state_dict": state}


def save_checkpoint(model: TrajectoryModel, path: str | Path) -> None:
    torch.save(checkpoint_dict(model), Path(path))


def load_checkpoint(path: str | Path) -> TrajectoryModel:
    """Rebuild a model from checkpoint.pt (weights_only: no code runs while loading)."""
    path = Path(path)
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as exc:
        raise ModelError(f"{path}: no such checkpoint") from exc
    except Exception as exc:  # noqa: BLE001 - refused or corrupt pickles
        raise ModelError(f"{path}: not a weights-only palmcast checkpoint ({exc.__class__.__name__})") from exc
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise ModelError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint (keys format, config, state_dict)")
    model = TrajectoryModel(ModelConfig.from_dict(ck["config"]))
    try:
        model.load_state_dict(ck["state_dict"], strict=True)
    except RuntimeError as exc:
        raise ModelError(f"{path}: state dict does not match its config: {str(exc)[:300]}") from exc
    return model.eval()


__all__ = ["CHECKPOINT_FORMAT", "checkpoint_dict", "load_checkpoint", "save_checkpoint"]
