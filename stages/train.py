"""Stage `train[variant]`: fit the trajectory model on the training clips.

Inputs: ``features`` (first.npy, goal.npy, index.csv), ``labels`` (trajectories.npy,
valid.npy, clips.csv with ``split``). Output ``model``: ``checkpoint.pt``
(weights_only-loadable: state dict + plain config), ``config.json``, ``loss.csv``,
``loss.png``, and with ``model.temperature: auto`` ``temperature.json`` (the sweep on
validation clips, palmcast.forecast.temperature) and ``temperature.png`` (spread against
error). Params: ``goal`` (bool), ``fraction`` (1.0 or 0.3: a seeded subset of
the training clips), ``model`` (palmcast.forecast.model.ModelConfig fields except the
token shape) and ``train`` (palmcast.forecast.train.TrainConfig fields except fraction),
``device`` (auto | cpu | cuda | cuda:N, `palmcast.runtime.device`) and ``compile`` (torch.compile).
``train.select: best_val`` returns the weights of the epoch with the lowest validation loss
(metric and ``config.json`` key ``selected_epoch``). The per-epoch training state lives in ``ctx.workdir``; a rerun that finds it resumes.
The manifest's metrics name the device, GPU, torch and CUDA versions it trained on.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from palmcast.engine import StageContext
from palmcast.forecast import temperature
from palmcast.forecast.checkpoint import save_checkpoint
from palmcast.forecast.figures import draw_spread_vs_error
from palmcast.forecast.model import ModelConfig
from palmcast.forecast.tokens import token_selection
from palmcast.forecast.train import (
    VAL_SPLITS,
    TrainConfig,
    TrainError,
    load_study,
    selected_epoch,
    split_datasets,
    train_model,
    write_history,
)
from palmcast.runtime.device import device_record, resolve_device


def run(ctx: StageContext) -> None:
    p = dict(ctx.params)
    device = resolve_device(p.pop("device", "auto"), "train.device")  # first: an absent GPU stops before any work
    compile_model = p.pop("compile", False)
    if not isinstance(compile_model, bool):
        raise TrainError(f"train.compile={compile_model!r}: must be true or false")
    goal = bool(p.pop("goal", False))
    fraction = float(p.pop("fraction", 1.0))
    model_p = dict(p.pop("model", {}))
    train_p = dict(p.pop("train", {}))
    if p:
        raise TrainError(f"train[{ctx.variant}]: unknown params {sorted(p)}; valid: goal, fraction, model, train, device, compile")
    auto_tau = model_p.get("temperature") == "auto"  # chosen on validation clips after training
    if auto_tau:
        model_p.pop("temperature")
    study = load_study(Path(ctx.inputs["features"]), Path(ctx.inputs["labels"]))
    model_p = token_selection(model_p, Path(ctx.inputs["features"]))
    tcfg = TrainConfig.from_dict({**train_p, "fraction": fraction})
    mcfg = ModelConfig.from_dict({**model_p, "goal": goal, "token_dim": study.first.shape[2],
                                  "num_tokens": study.first.shape[1], "horizon": study.traj.shape[1]})
    train_ds, val_ds = split_datasets(study, goal, tcfg)
    model, history = train_model(mcfg, tcfg, train_ds, val_ds, Path(ctx.workdir) / "train_state.pt", ctx.log.info,
                                 device=device, compile=compile_model,
                                 progress=lambda epochs: ctx.progress(epochs, len(epochs), "epochs"))
    out = Path(ctx.outputs["model"])
    out.mkdir(parents=True, exist_ok=True)
    tau = None
    if auto_tau:
        va = study.rows(VAL_SPLITS)
        if len(va) == 0:
            raise TrainError(f"train[{ctx.variant}]: model.temperature auto needs validation clips; give a number")
        tau = temperature.sweep(model, study.first[va], study.goal[va] if goal else None, study.traj[va],
                                study.valid[va])
        model.cfg = mcfg = replace(mcfg, temperature=tau["chosen"])
        (out / "temperature.json").write_text(json.dumps(tau, indent=2, sort_keys=True) + "\n")
        draw_spread_vs_error(tau, out / "temperature.png")
    save_checkpoint(model, out / "checkpoint.pt")
    epoch = selected_epoch(history, tcfg.select)  # the epoch whose weights are saved
    record = {"model": mcfg.__dict__, "train": tcfg.__dict__, "variant": ctx.variant, "selected_epoch": epoch,
              "train_clips": len(train_ds), "val_clips": len(val_ds), "parameters": model.num_parameters()}
    (out / "config.json").write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    write_history(history, out / "loss.csv", out / "loss.png")
    last = history[epoch - 1]  # the saved weights' epoch
    ctx.log_metrics(train_clips=len(train_ds), val_clips=len(val_ds), epochs=len(history), selected_epoch=epoch,
                    temperature=mcfg.temperature, train_loss=round(last["train_loss"], 5),
                    val_loss=round(last.get("val_loss", float("nan")), 5) if "val_loss" in last else None,
                    **device_record(device))
