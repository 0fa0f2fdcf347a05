"""What the report stage reads, gathered from its bound inputs into one `ReportInputs`.

Inputs are named as pipeline.yaml binds them: ``trials[<method>]``, ``metrics[<variant>]``,
``model[<variant>]``, ``calibration``, ``labels``, ``paper``. Store keys and the trials'
deploy parameters come from the engine (the stage context), never from the store's layout.
"""

from __future__ import annotations

import csv
import importlib.metadata
import json
import re
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from palmcast.report.errors import ReportError
from palmcast.report.render import ReportInputs, load_paper
from palmcast.trials.results import read_csv

PACKAGES = ("numpy", "torch", "mujoco", "opencv-python-headless", "mink", "scipy", "matplotlib",
            "pycolmap", "gymnasium-robotics", "palmcast")
VARIANT = re.compile(r"^(?P<name>[a-z_]+)\[(?P<variant>[^\]]+)\]$")


def variants(inputs: Mapping[str, Path], name: str) -> dict[str, Path]:
    """Inputs named ``name[<variant>]`` (a glob binding), by variant."""
    out: dict[str, Path] = {}
    for key, path in inputs.items():
        m = VARIANT.match(key)
        if m and m["name"] == name:
            out[m["variant"]] = Path(path)
    return out


def read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise ReportError(f"{path}: cannot read JSON ({e})") from None


def kept_epochs(models: Mapping[str, Path]) -> dict[str, tuple[int, int, str]]:
    """variant -> (the epoch whose weights were saved, epochs trained, ``train.select``), from each
    model's config.json (models trained before ``select`` existed kept their last epoch)."""
    out: dict[str, tuple[int, int, str]] = {}
    for v, d in sorted(models.items()):
        f = d / "config.json"
        if not f.is_file():
            continue
        c = read_json(f)
        train = c.get("train") if isinstance(c.get("train"), dict) else {}
        epochs = train.get("epochs")
        epoch = c.get("selected_epoch", epochs)
        if isinstance(epoch, int) and isinstance(epochs, int):
            out[v] = (epoch, epochs, str(train.get("select", "last")))
    return out


def loss_curves(models: Mapping[str, Path]) -> dict[str, tuple[list[float], list[float]]]:
    """``<variant> train`` / ``<variant> val`` -> (epochs, losses) from each model's loss.csv."""
    curves: dict[str, tuple[list[float], list[float]]] = {}
    for v, d in sorted(models.items()):
        f = d / "loss.csv"
        if not f.is_file():
            continue
        with f.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        for col in ("train_loss", "val_loss"):
            if rows and col in rows[0]:
                x = [float(r.get("epoch", i)) for i, r in enumerate(rows)]
                curves[f"{v} {col.split('_')[0]}"] = (x, [float(r[col]) for r in rows])
    return curves


def recordings(dirs: Mapping[str, Path]) -> dict[str, list[dict[str, Any]]]:
    """The recordings stage's index.json rows per method, each with the .rrd's ``path``."""
    out: dict[str, list[dict[str, Any]]] = {}
    for m, d in sorted(dirs.items()):
        if (d / "index.json").is_file():
            out[m] = [dict(r, path=d / r["file"]) for r in read_json(d / "index.json")]
    return out


def gate_markdown(inputs: Mapping[str, Path]) -> str | None:
    """The localisation stage's gate.md, when bound (``localisation``)."""
    path = Path(inputs["localisation"]) / "gate.md" if "localisation" in inputs else None
    return path.read_text(encoding="utf-8") if path is not None and path.is_file() else None


def criteria() -> list[str]:
    from palmcast.world.success import THRESHOLDS

    return [f"{k} = {v:.4g}" for k, v in asdict(THRESHOLDS).items()]


def versions() -> dict[str, str]:
    out = {}
    for p in PACKAGES:
        try:
            out[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            continue
    return out


def collect(inputs: Mapping[str, Path], keys: Mapping[str, str | None], params: Mapping[str, Any],
            profile: str, examples_per_method: int) -> ReportInputs:
    """Read every bound input. ``keys``/``params``: per input, the upstream store key and parameters."""
    if "paper" not in inputs:
        raise ReportError("report: input 'paper' (data/paper_results.yaml) is not bound in pipeline.yaml")
    trials = variants(inputs, "trials")
    if not trials:
        raise ReportError(f"report: no trials[<method>] input bound in pipeline.yaml (inputs: {sorted(inputs)})")
    rows = [r for m in sorted(trials) for r in read_csv(trials[m] / "trials.csv")]
    metrics_dirs = variants(inputs, "metrics")
    metrics = {v: read_json(d / "metrics.json") for v, d in metrics_dirs.items() if (d / "metrics.json").is_file()}
    metrics_md = {v: (d / "metrics.md").read_text(encoding="utf-8") for v, d in metrics_dirs.items()
                  if (d / "metrics.md").is_file()}
    calib = None
    if "calibration" in inputs:
        c = read_json(Path(inputs["calibration"]) / "calibration.json")
        calib = {"image_size": c.get("image_size"), "figures": c.get("figures", {}), "limits": c.get("limits", {}),
                 "gate_passed": c.get("gate", {}).get("passed")}
    quality = None
    if "labels" in inputs and (Path(inputs["labels"]) / "quality.json").is_file():
        quality = read_json(Path(inputs["labels"]) / "quality.json")
    ns = sorted({sum(1 for r in rows if (r["method"], r["table"], r["cell"]) == k)
                 for k in {(r["method"], r["table"], r["cell"]) for r in rows if r["table"] != "table3"}})
    execute = next((dict((params.get(f"trials[{m}]") or {}).get("execute", {})) for m in sorted(trials)
                    if params.get(f"trials[{m}]") is not None), None)
    return ReportInputs(
        profile=profile,
        rows=rows,
        paper=load_paper(Path(inputs["paper"])),
        trials_per_cell="/".join(map(str, ns)) if ns else 0,
        metrics=metrics,
        metrics_md=metrics_md,
        losses=loss_curves(variants(inputs, "model")),
        kept_epochs=kept_epochs(variants(inputs, "model")),
        label_quality=quality,
        calibration=calib,
        stage_keys={name: keys.get(name) or "(external)" for name in inputs if name != "paper"},
        packages=versions(),
        criteria=criteria(),
        examples_per_method=examples_per_method,
        execute=execute,
        examples={m: sorted((d / "examples").glob("*.png")) for m, d in trials.items() if (d / "examples").is_dir()},
        clips={m: sorted((d / "clips").glob("*.gif")) for m, d in trials.items() if (d / "clips").is_dir()},
        recordings=recordings(variants(inputs, "recordings")),
        label_sheets=sorted(Path(inputs["label_preview"]).glob("labels_*.png")) if "label_preview" in inputs else (),
        localisation_md=gate_markdown(inputs),
        backbone_inputs={k: Path(inputs[k]) for k in ("pretrain", "chain") if k in inputs},
        forecasts={v: sorted((d / "trajectories").glob("*.png")) for v, d in metrics_dirs.items()
                   if (d / "trajectories").is_dir()},
    )
