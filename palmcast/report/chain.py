"""The localisation chain as one Markdown table (the stage's chain.md and the report)."""

from __future__ import annotations

from typing import Any


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.1f}%"  # one decimal: 29.8% is not the 30% target


def markdown(rec: dict[str, Any], pretext: dict[str, Any] | None = None) -> str:
    """Each link's number, its target and whether it holds; ``pretext`` adds link 1 from the pretrain card."""
    hr, ind, tr = rec["hand_removal"], rec["in_domain"], rec["transfer"]
    rows = []
    if pretext:
        h, r = pretext["heldout"], pretext.get("robot_views") or {}
        rows.append(f"| 1. pretext: handle IoU / mean part IoU, held-out renders | "
                    f"{h['handle_iou'] or 0:.2f} / {h['mean_part_iou'] or 0:.2f} | – | |")
        if r:
            rows.append(f"| 1. the same on the robot's trial views (never trained on) | "
                        f"{r['handle_iou'] or 0:.2f} / {r['mean_part_iou'] or 0:.2f} | – | |")
    ok = lambda c: "yes" if c else "**no**"  # noqa: E731
    share = hr["handle_within_radius"]
    rows += [
        f"| 2. hand removal: a predicted handle within {rec['radius']:g} of the contact, "
        f"{hr['handle_clips']} handle clips' first frames | {_pct(share)} | ≥ 30% | {ok(share is not None and share >= 0.3)} |",
        f"| 3. in-domain: read-out fitted on {ind['train_clips']} training clips, {ind['validation_clips']} "
        f"validation clips (constant {ind['constant']:.3f}) | {ind['error']:.3f} ({ind['gain']:.2f}×) | ≥ 2× | "
        f"{ok(ind['gain'] >= 2)} |",
    ]
    told = rec.get("told_object")  # the same links, the read-out told which object the clip acts on
    if told:
        ti = told["in_domain"]
        rows.append(f"| 3. in-domain, told the clip's object (its noun; a probe) | {ti['error']:.3f} "
                    f"({ti['gain']:.2f}×) | – | |")
    rows.append(f"| 4. transfer: the same read-out on {tr['robot_views']} robot views (constant {tr['constant']:.3f}) | "
                f"{tr['error']:.3f} ({tr['gain']:.2f}×) | ≥ 2× | {ok(tr['gain'] >= 2)} |")
    if told:
        tt = told["transfer"]
        rows.append(f"| 4. transfer, told the trial's object (its task; a probe) | {tt['error']:.3f} "
                    f"({tt['gain']:.2f}×) | – | |")
    w = rec["readout_weights"]
    return ("| link | measured | target | holds |\n|---|---|---|---|\n" + "\n".join(rows) + "\n\n"
            f"Read-out weights: handle {w['handle']:.2f}, object {w['object']:.2f}, distance to centre "
            f"{w['centre_distance']:.2f}. On the robot's views a predicted handle lies within {rec['radius']:g} of "
            f"the contact in {_pct(hr['robot_handle_within_radius'])} of {hr['robot_handle_views']} handle views; "
            f"the read-out fitted on the robot views themselves reaches {tr['robot_fitted_error']:.3f}"
            + (f" ({told['transfer']['robot_fitted_error']:.3f} told the object)" if told else "") + ".\n")
