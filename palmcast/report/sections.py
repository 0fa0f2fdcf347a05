"""Report sections on the study's records besides the trials: label quality, the labels
preview, calibration and the rerun recordings. Each returns Markdown and writes what it
links (JSON records, copied PNGs and recordings) next to the report in ``out_dir``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from palmcast.trials.design import METHODS


def fmt_number(v: Any) -> str:
    """A JSON scalar for a table cell: 4 significant digits for floats."""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def write_json(data: Mapping[str, Any], path: Path) -> str:
    """Write ``data`` next to the report (sorted keys: byte-stable); return its file name."""
    import json

    path.write_text(json.dumps(data, indent=1, sort_keys=True, default=float) + "\n", encoding="utf-8")
    return path.name


def recordings_section(recordings: Mapping[str, Sequence[Mapping[str, Any]]], out_dir: Path) -> str:
    """Copy the recordings stage's ``.rrd`` files into ``recordings/`` next to the report; one line each."""
    import shutil

    lines = []
    for m in [m for m in METHODS if m in recordings]:
        for r in sorted(recordings[m], key=lambda r: str(r["file"])):
            (out_dir / "recordings").mkdir(exist_ok=True)
            shutil.copyfile(Path(r["path"]), out_dir / "recordings" / str(r["file"]))
            verdict = "success" if r.get("success") == "1" else f"failed: {str(r.get('failure_mode', '')).replace('_', ' ')}"
            lines.append(f"- **{m}** {r['table']}/{r['cell']}#{r['index']} ({r['task']}, {verdict}): "
                         f"[recordings/{r['file']}](recordings/{r['file']})")
    if not lines:
        return "_No recordings in this profile (stage `recordings`)._"
    return ("Replays of a few trials, recorded with [rerun](https://rerun.io) (open one with `rerun FILE.rrd`): "
            "the robot's links and joints at every control step, the robot camera's RGB and depth, the "
            "predicted (red) and executed (green) paths in 3D and in the image, and the object's state. "
            "The replay reproduces the trial's row in the tables exactly; the files are not byte-stable.\n\n"
            + "\n".join(lines))


# What the label-quality errors measure, in the words a reader needs (quality.json's "truth").
LABEL_ERRORS = {
    "palm_px_frame1": "palm position in frame-1 coordinates (px)",
    "palm_px_per_frame": "palm position in each frame (px)",
    "palm_px_interpolated_frame1": "palm position of interpolated frames (px)",
    "rot_deg_frame1": "palm rotation in frame-1 coordinates (°)",
    "rot_deg_per_frame": "palm rotation in each frame (°)",
    "scale_rel_error": "palm scale (relative)",
    "camera_motion_px": "camera motion (homography, px)",
}


def label_quality_section(quality: Mapping[str, Any] | None, out_dir: Path) -> str:
    """Clips kept and why the others went, and the label errors against the synthetic truth
    (median, p90, max); every other figure in ``label_quality.json`` next to the report."""
    if not quality:
        return "_Label quality: not bound in this profile._"
    name = write_json(quality, out_dir / "label_quality.json")
    lines = ["**Label quality** (labels stage)", ""]
    kept, n_in = quality.get("clips_kept"), quality.get("clips_in")
    if isinstance(kept, int) and isinstance(n_in, int):
        rej = {k: v for k, v in sorted((quality.get("rejections") or {}).items()) if v}
        why = "; rejected: " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in rej.items()) if rej else ""
        det = quality.get("frames_detected_fraction")
        seen = f"; a hand was detected in {100 * det:.1f}% of the frames" if isinstance(det, (int, float)) else ""
        lines += [f"{kept} of {n_in} clips kept{why}{seen}.", ""]
    truth = quality.get("truth") or {}
    errs = [(k, v) for k, v in truth.items() if isinstance(v, Mapping) and "median" in v]
    if errs:
        lines += ["| label error against the synthetic truth | median | p90 | max | frames |", "|---|---|---|---|---|"]
        order = [k for k in LABEL_ERRORS if k in truth] + sorted(k for k, _ in errs if k not in LABEL_ERRORS)
        for k in order:
            v = truth[k]
            lines.append(f"| {LABEL_ERRORS.get(k, k)} | {fmt_number(v['median'])} | {fmt_number(v.get('p90', math.nan))} "
                         f"| {fmt_number(v.get('max', math.nan))} | {v.get('n', '–')} |")
        lines.append("")
    lines.append(f"Every figure of the labels stage: [{name}]({name}).")
    return "\n".join(lines)


def label_sheets_section(sheets: Sequence[Path], out_dir: Path, count: int = 1) -> str:
    """The first ``count`` label_preview sheets, copied next to the report (empty when none)."""
    import shutil

    lines = []
    for p in sorted(sheets, key=lambda p: p.name)[:count]:
        name = f"labels_preview_{p.name}"
        shutil.copyfile(p, out_dir / name)
        lines.append(f"![labelled palm tracks]({name})")
    if not lines:
        return ""
    return ("\n\nClips with their labels (stage `label_preview`): on the first frame the labelled palm track "
            "h_1..h_T (green to red, filled dots where the hand was detected, rings where interpolated); on "
            "each frame the detected hands' boxes (white: right, grey: left) and step k of the track.\n\n"
            + "\n\n".join(lines))


def calibration_section(calib: Mapping[str, Any] | None, out_dir: Path) -> str:
    """Each calibration figure against its gate limit (the re-verification ones summed up in a
    line); the whole record in ``calibration.json`` next to the report."""
    if not calib:
        return "_Calibration: not bound in this profile._"
    name = write_json(calib, out_dir / "calibration.json")
    figs = {k: v for k, v in (calib.get("figures") or {}).items() if isinstance(v, (int, float))}
    lim = calib.get("limits") or {}
    gate = calib.get("gate_passed")
    size = calib.get("image_size")
    head = "**Calibration** (calibrate stage)" + (f", image {size[0]}×{size[1]} px" if size else "")
    lines = [head + (f"; gate {'passed' if gate else 'FAILED'}" if gate is not None else ""), ""]
    main = {k: v for k, v in figs.items() if not k.startswith("verify_")}
    verify = {k: v for k, v in figs.items() if k.startswith("verify_")}
    if main:
        lines += ["| quantity | value | limit | share of limit |", "|---|---|---|---|"]
        for k, v in sorted(main.items()):
            lm = lim.get(k)
            share = f"{100 * v / lm:.0f}%" if lm else "–"
            lines.append(f"| {k} | {fmt_number(v)} | {fmt_number(lm) if lm is not None else '–'} | {share} |")
        lines.append("")
    if verify:
        shares = {k: v / lim[k] for k, v in verify.items() if lim.get(k)}
        worst = max(shares, key=lambda k: shares[k]) if shares else None
        within = sum(s <= 1 for s in shares.values())
        lines.append(f"Re-verification on fresh views: {within} of {len(shares)} figures within their limits"
                     + (f" (largest: {worst} at {100 * shares[worst]:.0f}% of its limit)." if worst else "."))
        lines.append("")
    lines.append(f"The whole calibration record: [{name}]({name}).")
    return "\n".join(lines)
