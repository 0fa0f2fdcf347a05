"""Stage `report`: the paper's tables filled from every method's trials, figures, provenance.

Inputs (any may be unbound; the report says what is missing): ``trials[<method>]``
(trials' directories, e.g. bound as ``trials[*].trials``), ``metrics[<variant>]``
(evaluate: metrics.json, metrics.md), ``model[<variant>]`` (train: loss.csv),
``calibration`` (calibration.json), ``labels`` (quality.json), ``paper``
(data/paper_results.yaml). Output ``report``: ``report.md`` and PNG figures,
byte-stable (no wall times, hosts or commits). Params: ``profile`` (printed),
``examples_per_method``.
"""

from __future__ import annotations

import csv
import importlib.metadata
import json
import re
from dataclasses import asdict
from pathlib import Path
from typing import Any

from palmcast.engine import StageContext
from palmcast.report import ReportError, ReportInputs, build, load_paper
from palmcast.report.headline import headline_metrics
from palmcast.trials.results import read_csv

PACKAGES = ("numpy", "torch", "mujoco", "opencv-python-headless", "mink", "scipy", "matplotlib",
            "pycolmap", "gymnasium-robotics", "palmcast")
VARIANT = re.compile(r"^(?P<name>[a-z_]+)\[(?P<variant>[^\]]+)\]$")


def _variants(ctx: StageContext, name: str) -> dict[str, Path]:
    """Inputs named ``name[<variant>]`` (a glob binding), or ``name`` alone (variant = ctx.variant or name)."""
    out: dict[str, Path] = {}
    for key, path in ctx.inputs.items():
        m = VARIANT.match(key)
        if m and m["name"] == name:
            out[m["variant"]] = Path(path)
    return out


def _json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise ReportError(f"{path}: cannot read JSON ({e})") from None


def artifact_key(path: Path) -> str:
    """The store key of an input (``artifacts/<aa>/<key>/<output>``), or ``(external)``."""
    parent = path.parent
    if parent.parent.name == parent.name[:2] and len(parent.name) > 8:
        return parent.name
    return "(external)"


def _execute_params(trials: dict[str, Path]) -> dict[str, Any] | None:
    """``trials.execute`` as the trials ran it, from the first method's artifact manifest (None if external)."""
    for m in sorted(trials):
        manifest = trials[m].parent / "manifest.json"
        if manifest.is_file():
            return dict(_json(manifest).get("components", {}).get("params", {}).get("execute", {}))
    return None


def _losses(models: dict[str, Path]) -> dict[str, tuple[list[float], list[float]]]:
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


def _criteria() -> list[str]:
    from palmcast.world.success import THRESHOLDS

    return [f"{k} = {v:.4g}" for k, v in asdict(THRESHOLDS).items()]


def _versions() -> dict[str, str]:
    out = {}
    for p in PACKAGES:
        try:
            out[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            continue
    return out


def run(ctx: StageContext) -> None:
    """Read every bound input, build ``report/report.md`` and its figures."""
    if "paper" not in ctx.inputs:
        raise ReportError("stages/report.py: input 'paper' (data/paper_results.yaml) is not bound")
    trials = _variants(ctx, "trials")
    if not trials:
        raise ReportError(f"stages/report.py: no trials[<method>] input bound (inputs: {sorted(ctx.inputs)})")
    rows = [r for m in sorted(trials) for r in read_csv(trials[m] / "trials.csv")]
    metrics_dirs = _variants(ctx, "metrics")
    metrics = {v: _json(d / "metrics.json") for v, d in metrics_dirs.items() if (d / "metrics.json").is_file()}
    metrics_md = {v: (d / "metrics.md").read_text(encoding="utf-8") for v, d in metrics_dirs.items()
                  if (d / "metrics.md").is_file()}
    calib = None
    if "calibration" in ctx.inputs:
        c = _json(Path(ctx.inputs["calibration"]) / "calibration.json")
        calib = {"image_size": c.get("image_size"), "figures": c.get("figures", {}), "limits": c.get("limits", {}),
                 "gate_passed": c.get("gate", {}).get("passed")}
    quality = None
    if "labels" in ctx.inputs and (Path(ctx.inputs["labels"]) / "quality.json").is_file():
        quality = _json(Path(ctx.inputs["labels"]) / "quality.json")
    ns = sorted({sum(1 for r in rows if (r["method"], r["table"], r["cell"]) == k)
                 for k in {(r["method"], r["table"], r["cell"]) for r in rows if r["table"] != "table3"}})
    keys = {name: artifact_key(Path(p)) for name, p in ctx.inputs.items() if name != "paper"}
    inp = ReportInputs(
        profile=str(ctx.params.get("profile", "unnamed")),
        rows=rows,
        paper=load_paper(Path(ctx.inputs["paper"])),
        trials_per_cell="/".join(map(str, ns)) if ns else 0,
        metrics=metrics,
        metrics_md=metrics_md,
        losses=_losses(_variants(ctx, "model")),
        label_quality=quality,
        calibration=calib,
        stage_keys=keys,
        packages=_versions(),
        criteria=_criteria(),
        examples_per_method=int(ctx.params.get("examples_per_method", 3)),
        execute=_execute_params(trials),
        examples={m: sorted((d / "examples").glob("*.png")) for m, d in trials.items() if (d / "examples").is_dir()},
        clips={m: sorted((d / "clips").glob("*.gif")) for m, d in trials.items() if (d / "clips").is_dir()},
        forecasts={v: sorted((d / "trajectories").glob("*.png")) for v, d in metrics_dirs.items()
                   if (d / "trajectories").is_dir()},
    )
    out = Path(ctx.outputs["report"])
    build(inp, out)
    ctx.log_metrics(trials=len(rows), methods=len(trials), **headline_metrics(rows, metrics))
