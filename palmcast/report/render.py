"""Assemble `report.md` and its figures from the study's artifacts; byte-stable.

The report holds only what the inputs determine: counts, intervals, metrics,
artifact keys and package versions, never wall times, hosts or commits (those
live in the run record). Same inputs, same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from string import Template
from typing import Any

import yaml

from palmcast.report import figures
from palmcast.report.backbone import backbone_section
from palmcast.report.errors import ReportError
from palmcast.report.results import write_results
from palmcast.report.sections import (
    calibration_section,
    fmt_number,
    label_quality_section,
    label_sheets_section,
    recordings_section,
)
from palmcast.report.tables import (
    TABLE1_METHODS,
    TABLE2_METHODS,
    Row,
    Table,
    action_table,
    comparison_table,
    count_cell,
    diagnosis_table,
    door_angles,
    failure_table,
    fmt_interval,
    fmt_p,
    fmt_rate,
    paired_comparison,
    robot_view_table,
    table1,
    table2,
    table3,
)
from palmcast.trials.design import METHODS, TABLE1, TABLE2

TEMPLATE_PATH = Path(__file__).with_name("template.md")

DIFFERENCES = (
    "The robot, scenes and camera are simulated (MuJoCo), not a real Franka with a RealSense; "
    "the training videos come from the bundled synthetic smoke world in the smoke profile.",
    "The 3D scene-flow baseline substitutes RAFT-3D (CUDA and downloaded weights) with OpenCV "
    "DIS dense optical flow between the initial and goal RGB images, lifted to 3D with both depth "
    "images and the calibrated intrinsics; the dominant (median) 3D motion of the moving region "
    "drives the end effector from that region's centroid through the same deploy/IK path.",
    "The Panda hand stands in for the paper's Robotiq two-finger gripper.",
    "Each trial executes one sample from the model's prior, as the paper describes; no sample is picked.",
    "The random baseline and the oracle are not in the paper: they bound the sim results from below and above.",
)


@dataclass
class ReportInputs:
    """Everything the report reads, already loaded.

    ``rows``: all methods' trials rows; ``paper``: data/paper_results.yaml;
    ``metrics``: evaluate's metrics.json per variant; ``losses``: per variant
    (steps, values); ``provenance``: profile, stage keys, package versions.
    """

    profile: str
    rows: Sequence[Row]
    paper: Mapping[str, Any]
    trials_per_cell: int | str
    metrics: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    metrics_md: Mapping[str, str] = field(default_factory=dict)
    examples: Mapping[str, Sequence[Path]] = field(default_factory=dict)
    clips: Mapping[str, Sequence[Path]] = field(default_factory=dict)  # trial GIFs per method
    recordings: Mapping[str, Sequence[Mapping[str, Any]]] = field(default_factory=dict)  # method -> index.json rows + "path"
    label_sheets: Sequence[Path] = ()  # label_preview's contact sheets
    localisation_md: str | None = None  # the localisation gate's gate.md
    backbone_inputs: Mapping[str, Path] = field(default_factory=dict)  # pretrain, chain (palmcast.report.backbone)
    forecasts: Mapping[str, Sequence[Path]] = field(default_factory=dict)  # variant -> evaluate's figures
    losses: Mapping[str, tuple[Sequence[float], Sequence[float]]] = field(default_factory=dict)
    kept_epochs: Mapping[str, tuple[int, int, str]] = field(default_factory=dict)  # variant -> (epoch, of, select)
    label_quality: Mapping[str, Any] | None = None
    calibration: Mapping[str, Any] | None = None
    stage_keys: Mapping[str, str] = field(default_factory=dict)
    packages: Mapping[str, str] = field(default_factory=dict)
    door_key: str = "hinge"
    door_open_deg: float = 5.0
    criteria: Sequence[str] = ()
    examples_per_method: int = 3
    execute: Mapping[str, Any] | None = None  # the trials' deploy params (trials.execute), when known


def load_paper(path: Path) -> dict[str, Any]:
    """Read data/paper_results.yaml and check it has the three tables."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as e:
        raise ReportError(f"{path}: cannot read the paper's results: {e}") from None
    for k in ("table1", "table2", "table3", "door_histogram", "failures"):
        if not isinstance(data, dict) or k not in data:
            raise ReportError(f"{path}: missing section {k!r}; needs table1, table2, table3, door_histogram, failures")
    return data


def markdown_table(t: Table) -> str:
    """A `Table` as a GitHub Markdown table, with its title as a heading and notes below."""
    lines = [f"### {t.title}", ""]
    if not t.rows:
        lines.append("_No trials ran for this table in this profile._")
    else:
        lines.append("| " + " | ".join(t.header) + " |")
        lines.append("|" + "|".join(["---"] * len(t.header)) + "|")
        lines.extend("| " + " | ".join(r) + " |" for r in t.rows)
    lines.extend(["", *(f"_{n}_" for n in t.notes)])
    return "\n".join(lines).rstrip()


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dict → {"a.b.c": scalar} (lists of scalars joined; other lists skipped)."""
    out: dict[str, Any] = {}
    for k in sorted(d):
        v = d[k]
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        elif isinstance(v, (list, tuple)):
            if all(isinstance(x, (int, float, str, bool)) for x in v) and len(v) <= 8:
                out[key] = ", ".join(fmt_number(x) for x in v)
        else:
            out[key] = v
    return out


def demote(md: str, levels: int = 2) -> str:
    """Markdown with every heading pushed ``levels`` deeper (to nest a document in the report)."""
    out = []
    for line in md.strip().splitlines():
        out.append("#" * levels + line if line.startswith("#") else line)
    return "\n".join(out)


def metrics_section(metrics: Mapping[str, Mapping[str, Any]], metrics_md: Mapping[str, str] | None = None) -> str:
    """Evaluate's own Markdown per variant when given; else one row per metric, one column per variant."""
    if metrics_md:
        return "\n\n".join(f"### Variant `{v}`\n\n{demote(metrics_md[v])}" for v in sorted(metrics_md))
    if not metrics:
        return "_No forecasting metrics were bound in this profile._"
    variants = sorted(metrics)
    flat = {v: flatten(metrics[v]) for v in variants}
    keys = sorted({k for f in flat.values() for k in f})
    lines = ["| metric | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]
    for k in keys:
        lines.append(f"| {k} | " + " | ".join(fmt_number(flat[v][k]) if k in flat[v] else "–" for v in variants) + " |")
    return "\n".join(lines)


def summary_lines(inp: ReportInputs) -> list[str]:
    """The pass/fail statements the study must meet, with their figures."""
    rows = inp.rows
    out = []
    oracle = [count_cell(rows, "oracle", c) for c in (*TABLE1, *TABLE2)]
    k, n = sum(i.k for i in oracle), sum(i.n for i in oracle)
    if n:
        worst = min((i.rate, c.key) for i, c in zip(oracle, (*TABLE1, *TABLE2), strict=True) if i.n)
        out.append(
            f"- Oracle (scripted from the true object geometry, same deploy path): {k}/{n} = "
            f"{fmt_rate(k, n)} overall (target ≥ 90%); weakest cell {worst[1]} at {fmt_rate(*_kn(oracle, worst[1]))}."
        )
    # (method, baseline, cells, alpha, verdict if p < alpha, verdict otherwise): each learned method
    # against random, then what uncond and goal owe to the image (the blind ablation)
    claims = [(m, "random", cells, 0.01, "better than random (p < 0.01)", "NOT clearly better than random")
              for m, cells in (("uncond", TABLE1), ("uncond-30", TABLE1), ("goal", TABLE2), ("goal-30", TABLE2),
                               ("scene_flow", TABLE2))]
    claims += [(m, "blind", cells, 0.05, "it reads the image to its benefit (p < 0.05)", "no measurable gain from the image")
               for m, cells in (("uncond", TABLE1), ("goal", TABLE2))]
    for m, base, cells, alpha, good, bad in claims:
        c = paired_comparison(rows, m, base, cells)
        if not c.n_pairs:
            continue
        who = f"{m}" if base == "random" else f"{m} against the same model trained without images (blind)"
        tail = f"; separated intervals in {c.cells_separated}/{c.cells} cells." if base == "random" else "."
        out.append(f"- {who}: {c.method_successes}/{c.n_pairs} vs {'random ' if base == 'random' else ''}"
                   f"{c.baseline_successes}/{c.n_pairs} on the same seeds; exact McNemar p = {fmt_p(c.p_value)}: "
                   f"{good if c.p_value < alpha else bad}{tail}")
    return out or ["_No trials in this run._"]


def _kn(intervals: Sequence[Any], key: str) -> tuple[int, int]:
    """(k, n) of the cell ``key`` among Tables 1–2's cells, in ``intervals``' order."""
    iv = intervals[[c.key for c in (*TABLE1, *TABLE2)].index(key)]
    return iv.k, iv.n


def _image_lines(images: Mapping[str, Sequence[Path]], names: Sequence[str], out_dir: Path, prefix: str,
                 per_name: int) -> list[str]:
    """Copy up to ``per_name`` images of each name next to the report; one Markdown line per name."""
    import shutil

    lines = []
    for m in [m for m in names if m in images]:
        chosen = sorted(images[m], key=lambda p: p.name)[:per_name]
        links = []
        for p in chosen:
            name = f"{prefix}_{m}_{p.name}"
            shutil.copyfile(p, out_dir / name)
            links.append(f"![{m} {p.stem}]({name})")
        if links:
            lines.append(f"**{m}**: " + " ".join(links))
    return lines


def examples_section(examples: Mapping[str, Sequence[Path]], out_dir: Path, per_method: int = 3) -> str:
    """Copy up to ``per_method`` example images of each method next to the report; Markdown links."""
    lines = _image_lines(examples, METHODS, out_dir, "example", per_method)
    if not lines:
        return "_No example images in the trials artifacts._"
    return ("Initial image of a trial with the executed trajectory's pixel path (red; green dot: start).\n\n"
            + "\n\n".join(lines))


def clips_section(clips: Mapping[str, Sequence[Path]], out_dir: Path, per_method: int = 3) -> str:
    """Copy up to ``per_method`` trial GIFs of each method next to the report; Markdown links."""
    lines = _image_lines(clips, METHODS, out_dir, "clip", per_method)
    if not lines:
        return "_No trial clips in the trials artifacts (trials.clips is 0)._"
    return ("The robot camera during a trial (caption: method, cell, outcome).\n\n" + "\n\n".join(lines))


def forecasts_section(forecasts: Mapping[str, Sequence[Path]], out_dir: Path, per_variant: int = 3) -> str:
    """Evaluate's figures: the model's K samples over validation clips' first frames, with the labels."""
    lines = _image_lines(forecasts, sorted(forecasts), out_dir, "forecast", per_variant)
    if not lines:
        return "_No forecast figures in the evaluate artifacts._"
    return ("First frame of a validation clip: the labelled palm path (green, dot at h_1) and the model's "
            "K prior samples (red).\n\n" + "\n\n".join(lines))


def paper_gaps(rows: Sequence[Row], paper: Mapping[str, Any]) -> list[str]:
    """Cells whose paper figure lies outside our Wilson 95% interval, with both numbers."""
    out = []
    for table, cells in (("table1", TABLE1), ("table2", TABLE2)):
        for m, ref in paper[table]["rows"].items():
            for c in cells:
                iv = count_cell(rows, m, c)
                p = ref.get(c.name)
                if iv.n and p is not None and not iv.low <= p / 100 <= iv.high:
                    side = "above" if iv.low > p / 100 else "below"
                    out.append(f"{table} {m} {c.name}: {fmt_interval(iv)} is {side} the paper's {p}%")
    return out


def provenance_section(inp: ReportInputs) -> str:
    """Profile, artifact keys of every stage read, package versions."""
    lines = [f"- profile: `{inp.profile}`", "- artifacts (stage → key):"]
    lines.extend(f"  - `{s}`: `{k}`" for s, k in sorted(inp.stage_keys.items()))
    lines.append("- packages: " + ", ".join(f"{p} {v}" for p, v in sorted(inp.packages.items())))
    lines.append("- wall times, host and commit: in the run record (`palmcast show`), not here, so this file is byte-stable.")
    return "\n".join(lines)


def report_figures(inp: ReportInputs, order: Sequence[str]) -> dict[str, Any]:
    """Every figure of the report, by file name (matplotlib Figures; `build` saves them)."""
    rows, paper = inp.rows, inp.paper
    t1_methods = [m for m in TABLE1_METHODS if m in order]
    t2_methods = [m for m in TABLE2_METHODS if m in order]
    out = {
        "success_table1.png": figures.success_figure(rows, TABLE1, t1_methods, paper["table1"]["rows"], "Table 1"),
        "success_table2.png": figures.success_figure(rows, TABLE2, t2_methods, paper["table2"]["rows"], "Table 2"),
        "failure_modes.png": figures.failure_figure(rows, order),
    }
    openings = [math.degrees(f - i) for i, f in door_angles(rows, "uncond", inp.door_key)]
    out["door_histogram.png"] = figures.door_histogram_figure(
        openings, inp.door_open_deg, "Unconditioned model, door starts closed")
    if inp.losses:
        out["loss_curves.png"] = figures.loss_figure(inp.losses, marks={v: e for v, (e, _, _) in inp.kept_epochs.items()})
    if inp.calibration and inp.calibration.get("figures"):
        figs = {k: float(v) for k, v in inp.calibration["figures"].items()}
        lim = {k: float(v) for k, v in (inp.calibration.get("limits") or {}).items()}
        rel = {k: v / lim[k] for k, v in figs.items() if lim.get(k)}  # one axis fits every figure
        if rel:
            out["calibration.png"] = figures.bars_figure(
                rel, "Calibration figures against their gate limits (red: the limit)", "fraction of the limit",
                {k: 1.0 for k in rel})
    return out


def build(inp: ReportInputs, out_dir: Path, template: Path = TEMPLATE_PATH) -> Path:
    """Write ``report.md`` and its PNG figures into ``out_dir``; return the report path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows, paper = inp.rows, inp.paper
    unknown = sorted({r["method"] for r in rows} - set(METHODS))
    if unknown:
        raise ReportError(f"trials rows name unknown methods {unknown}; valid: {', '.join(METHODS)}")
    order = [m for m in METHODS if any(r["method"] == m for r in rows)]

    for name, fig in report_figures(inp, order).items():
        figures.save_png(fig, out_dir / name)
    pairs = door_angles(rows, "uncond", inp.door_key)
    opened = sum(math.degrees(f - i) > inp.door_open_deg for i, f in pairs)
    door_text = (
        f"{opened}/{len(pairs)} trials of the unconditioned model from a closed door (Table 1's open-door trials) "
        f"open it by more than {inp.door_open_deg:g}° ({fmt_rate(opened, len(pairs)) if pairs else '–'}); "
        "how far each trial opened it in the histogram below (the dashed line is that threshold)."
    )
    training = "![training loss](loss_curves.png)" if inp.losses else "_No loss curves were bound._"
    if inp.kept_epochs:
        rule = {"best_val": "the lowest validation loss", "last": "the last epoch"}
        kept = "; ".join(f"{v} epoch {e} of {n} ({rule.get(sel, sel)})" for v, (e, n, sel) in sorted(inp.kept_epochs.items()))
        training += f"\n\n_Weights kept (`train.select`; circles in the figure): {kept}._"
    calib_fig = "\n\n![calibration figures](calibration.png)" if (out_dir / "calibration.png").exists() else ""
    criteria = "\n".join(f"- {c}" for c in inp.criteria)
    text = Template(Path(template).read_text(encoding="utf-8")).substitute(
        profile=inp.profile,
        trials_per_cell=inp.trials_per_cell,
        summary="\n".join(summary_lines(inp)) + (f"\n\nSuccess criteria (from the robot world):\n\n{criteria}" if criteria else ""),
        table1=markdown_table(table1(rows, paper)),
        table2=markdown_table(table2(rows, paper)),
        table3=markdown_table(table3(rows, paper)),
        door_paper=paper["door_histogram"]["text"] + f" (of {paper['door_histogram']['trials']} trials).",
        door_text=door_text,
        failures=markdown_table(failure_table(rows, order, paper)),
        actions=markdown_table(action_table(rows, order)),
        diagnosis="\n\n".join([*(markdown_table(tab) for tab in (diagnosis_table(inp.metrics),
                                                                     robot_view_table(inp.metrics)) if tab is not None),
                                 *([inp.localisation_md.strip()] if inp.localisation_md else [])]),
        comparisons=markdown_table(comparison_table(rows)),
        metrics=metrics_section(inp.metrics, inp.metrics_md),
        examples=examples_section(inp.examples, out_dir, inp.examples_per_method),
        clips=clips_section(inp.clips, out_dir, inp.examples_per_method),
        recordings=recordings_section(inp.recordings, out_dir),
        forecasts=forecasts_section(inp.forecasts, out_dir, inp.examples_per_method),
        quality=label_quality_section(inp.label_quality, out_dir) + label_sheets_section(inp.label_sheets, out_dir),
        calibration=calibration_section(inp.calibration, out_dir) + calib_fig,
        backbone=backbone_section(inp.backbone_inputs, out_dir),
        training=training,
        differences="\n".join(f"- {d}" for d in (*DIFFERENCES, *deploy_difference(inp.execute)))
        + _gaps_text(paper_gaps(rows, paper)),
        provenance=provenance_section(inp),
    )
    path = out_dir / "report.md"
    path.write_text(text.rstrip() + "\n", encoding="utf-8")
    write_results(out_dir / "results.json", rows, inp.metrics)
    return path


def deploy_difference(execute: Mapping[str, Any] | None) -> list[str]:
    """The deploy choices the paper is silent on, as the trials ran them (``trials.execute``)."""
    if execute is None:
        return []
    from palmcast.deploy.execute import ExecuteParams  # noqa: PLC0415 (defaults only; no simulator)

    defaults = ExecuteParams()
    rule = execute.get("depth_rule", defaults.depth_rule)
    grasp = execute.get("grasp_at", defaults.grasp_at)
    rows = int(execute.get("surface_rows", defaults.surface_rows))
    depth = {
        "table": "the first row's ray meets the table (the paper's rule)",
        "depth": "the first row takes the depth image's depth at its pixel",
        "surface": "the palm touches the depth image's surface at one of "
        + (f"the first {rows} rows" if rows > 0 else "its rows") + " and stays in front of it at the others",
    }.get(rule, rule)
    close = ("at the first waypoint that comes within grasp distance of the object" if grasp == "reach"
             else "only at the first waypoint")
    return [f"How a forecast is executed where the paper is silent (docs/robot.md): depth rule `{rule}` "
            f"({depth}); the gripper closes {close}. A human clip starts before contact, so its "
            "forecast reaches the handle at about row 3, not at row 1 as the oracle's does."]


def _gaps_text(gaps: Sequence[str]) -> str:
    if not gaps:
        return "\n\nEvery paper figure of Tables 1–2 lies inside our 95% interval for the same cell."
    return (
        "\n\nCells where the paper's figure lies outside our 95% interval (the simulated world is "
        "cleaner than a real kitchen table — one object, known geometry, no clutter — and the smoke "
        "model is trained on the synthetic smoke world, not EPIC-KITCHENS, so rates can differ either way):\n\n"
        + "\n".join(f"- {g}" for g in gaps)
    )


def cell_summary(rows: Sequence[Row], method: str) -> dict[str, str]:
    """cell key → formatted interval, for ``method`` (used by tests and the CLI)."""
    return {c.key: fmt_interval(count_cell(rows, method, c)) for c in (*TABLE1, *TABLE2)}
