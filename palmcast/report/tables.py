"""The paper's tables filled from trials.csv rows, in the paper's layout.

Every number is a count over the results rows (``k/N``), with a Wilson 95%
interval and the paper's figure beside it. Functions return `Table` values
(header + string cells) that `render` turns into Markdown; the counts behind
them come from `count_cell` / `count_outcome`, so a test can recount.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from palmcast.trials.design import (
    FAILURE_MODES,
    TABLE1,
    TABLE2,
    TABLE3_CONFIGS,
    TABLE3_GOAL,
    TABLE3_UNCOND,
    Cell,
)
from palmcast.trials.results import outcome, state
from palmcast.trials.stats import Interval, intervals_separated, mcnemar_exact, wilson

Row = Mapping[str, str]

METHOD_LABELS: dict[str, str] = {
    "uncond": "Our method",
    "uncond-30": "Our method (less data)",
    "goal": "Our method",
    "goal-30": "Our (less data)",
    "uncond-refined": "Our method, grasp refined from RGB-D (ablation: not in the paper)",
    "goal-refined": "Our method, grasp refined from RGB-D (ablation: not in the paper)",
    "blind": "Our model trained without images (ablation: not in the paper)",
    "scene_flow": "3D Scene Flow (DIS optical flow + depth; RAFT-3D substitute)",
    "random": "Random baseline (not in the paper)",
    "oracle": "Oracle (upper bound; not in the paper)",
}
COLUMN_LABELS: dict[str, str] = {
    "drawer": "Drawer",
    "door": "Door",
    "toaster": "Toaster",
    "bowl": "Bowl",
    "veggies": "Veggies",
    "open_drawer": "Open Drawer",
    "open_door": "Open Door",
    "close_drawer": "Close Drawer",
    "close_door": "Close Door",
    "move_bowl": "Move Bowl",
    "move_veggies": "Move Veggies",
    "top_open": "Top Open",
    "bottom_open": "Bottom Open",
    "bottom_close": "Bottom Close",
    "average": "Average",
}


@dataclass(frozen=True)
class Table:
    """A rendered table: a title, a header row, body rows of strings, and notes."""

    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    notes: tuple[str, ...] = ()


def _cell_rows(rows: Sequence[Row], method: str, cell: Cell) -> list[Row]:
    return [r for r in rows if r["method"] == method and r["table"] == cell.table and r["cell"] == cell.name]


def count_cell(rows: Sequence[Row], method: str, cell: Cell) -> Interval:
    """Successes k of N trials of ``method`` in ``cell``, with the Wilson interval."""
    sel = _cell_rows(rows, method, cell)
    return wilson(sum(r["success"] == "1" for r in sel), len(sel))


def count_outcome(rows: Sequence[Row], method: str, cell: Cell, task: str) -> Interval:
    """Trials of ``method`` in ``cell`` whose reached configuration includes ``task``."""
    sel = _cell_rows(rows, method, cell)
    return wilson(sum(task in outcome(r) for r in sel), len(sel))


def pooled(intervals: Sequence[Interval]) -> Interval:
    """All cells' trials pooled: (Σk)/(ΣN) with its Wilson interval (= the mean rate at equal N)."""
    return wilson(sum(i.k for i in intervals), sum(i.n for i in intervals))


def fmt_pct(x: float) -> str:
    """A fraction as a whole percentage (round half to even on the exact value)."""
    return f"{round(100 * x):d}%"


def fmt_rate(k: int, n: int) -> str:
    """``k/n`` as a percentage: whole percent, except that only 0/n reads 0% and only n/n 100%
    (219/220 is 99.5%, not 100%; 1/300 is 0.3%): decimals are added until it is honest."""
    if n <= 0:
        return "–"
    x = 100 * k / n
    text = f"{round(x):d}%"
    digits = 0
    while 0 < k < n and float(text[:-1]) in (0.0, 100.0) and digits < 6:
        digits += 1
        text = f"{x:.{digits}f}%"
    return text


def fmt_interval(iv: Interval, paper: Any = None) -> str:
    """``k/N · p% [lo–hi]`` plus ``· paper X`` when the paper has a figure."""
    if iv.n == 0:
        text = "–"
    else:
        text = f"{iv.k}/{iv.n} · {fmt_rate(iv.k, iv.n)} [{round(100 * iv.low)}–{round(100 * iv.high)}]"
    if paper is None:
        return text
    if isinstance(paper, (list, tuple)):
        return f"{text} · paper {paper[0]}/{paper[1]}"
    return f"{text} · paper {paper}%"


def _methods_present(rows: Sequence[Row], cells: Sequence[Cell], order: Sequence[str]) -> list[str]:
    keys = {(r["method"], r["table"], r["cell"]) for r in rows}
    return [m for m in order if any((m, c.table, c.name) in keys for c in cells)]


def success_table(
    rows: Sequence[Row],
    cells: Sequence[Cell],
    order: Sequence[str],
    paper: Mapping[str, Mapping[str, Any]],
    title: str,
    notes: Sequence[str] = (),
) -> Table:
    """Rows = methods (in ``order``, those present), columns = cells + Average."""
    header = ("", *(COLUMN_LABELS[c.name] for c in cells), "Average")
    body = []
    for m in _methods_present(rows, cells, order):
        ivs = [count_cell(rows, m, c) for c in cells]
        ref = paper.get(m, {})
        body.append(
            (
                METHOD_LABELS[m],
                *(fmt_interval(iv, ref.get(c.name)) for iv, c in zip(ivs, cells, strict=True)),
                fmt_interval(pooled(ivs), ref.get("average")),
            )
        )
    return Table(title, header, tuple(body), tuple(notes))


# The rows of Tables 1 and 2, in order (the tables and their figures): the paper's methods, the
# ablations, the baselines.
TABLE1_METHODS = ("uncond", "uncond-30", "uncond-refined", "blind", "random", "oracle")
TABLE2_METHODS = ("goal", "goal-30", "goal-refined", "blind", "scene_flow", "random", "oracle")


def table1(rows: Sequence[Row], paper: Mapping[str, Any]) -> Table:
    """Table 1: the unconditional model per object (plus random and oracle rows)."""
    return success_table(
        rows,
        TABLE1,
        TABLE1_METHODS,
        paper["table1"]["rows"],
        "Table 1 — unconditioned model, success per object",
        ("Success: the object's state changed plausibly (drawer/door/toaster open↔closed, "
         "bowl moved without toppling, at least half the veggies moved). "
         "Drawer aggregates top and bottom drawers; Average pools all trials.",),
    )


def table2(rows: Sequence[Row], paper: Mapping[str, Any]) -> Table:
    """Table 2: the goal-conditioned model per goal category (plus scene flow, random, oracle)."""
    return success_table(
        rows,
        TABLE2,
        TABLE2_METHODS,
        paper["table2"]["rows"],
        "Table 2 — goal-conditioned model, success per goal category",
        ("Success: the goal state of the task was reached. Top and bottom drawers aggregated. "
         "Random and oracle get no goal image; they are scored on the same goal.",),
    )


def table3(rows: Sequence[Row], paper: Mapping[str, Any]) -> Table:
    """Table 3: the two-drawer scene; unconditioned counted by configuration reached, goal per goal."""
    ref = paper["table3"]["rows"]
    header = ("Final config reached / goal", *(COLUMN_LABELS[c] for c in TABLE3_CONFIGS))
    body = []
    n_unc = len(_cell_rows(rows, "uncond", TABLE3_UNCOND))
    if n_unc:
        body.append(
            (
                f"Unconditioned ({n_unc} trials overall)",
                *(fmt_interval(count_outcome(rows, "uncond", TABLE3_UNCOND, t), ref["uncond"].get(c))
                  for c, t in TABLE3_CONFIGS.items()),
            )
        )
    n_goal = sorted({len(_cell_rows(rows, "goal", c)) for c in TABLE3_GOAL})
    if n_goal != [0]:
        body.append(
            (
                f"Goal-conditioned ({'/'.join(map(str, n_goal))} trials each)",
                *(fmt_interval(count_cell(rows, "goal", c), ref["goal"].get(c.name)) for c in TABLE3_GOAL),
            )
        )
    return Table(
        "Table 3 — bottom drawer half open, top drawer closed",
        header,
        tuple(body),
        ("A trial counts for a configuration when that task's success criterion holds at its end "
         "(one unconditioned trial may reach none or several).",),
    )


def failure_counts(rows: Sequence[Row], method: str) -> Counter[str]:
    """Failure modes of ``method``'s failed trials."""
    return Counter(r["failure_mode"] for r in rows if r["method"] == method and r["success"] == "0")


def failure_table(rows: Sequence[Row], order: Sequence[str], paper: Mapping[str, Any]) -> Table:
    """Failure-mode breakdown per method: count and share of that method's failures."""
    ref = paper.get("failures", {})
    header = ("Method", "Trials", "Failures", *(m.replace("_", " ") for m in FAILURE_MODES))
    body = []
    for m in order:
        n = sum(r["method"] == m for r in rows)
        if not n:
            continue
        fc = failure_counts(rows, m)
        total = sum(fc.values())
        paper_key = "uncond" if m.startswith("uncond") else "goal" if m.startswith("goal") else None
        cells = []
        for mode in FAILURE_MODES:
            share = f"{fc[mode]} ({fmt_rate(fc[mode], total)})" if total else "0"
            p = ref.get(paper_key, {}).get(mode) if paper_key else None
            cells.append(share if p is None else f"{share} · paper ~{p}%")
        body.append((f"{m}", str(n), str(total), *cells))
    return Table(
        "Failure modes (share of each method's failures)",
        header,
        tuple(body),
        ("no contact: the gripper never touched the object; stuck: contact, but the object did not "
         "change state; wrong goal: a plausible change, but not the goal's (goal-conditioned cells).",),
    )


ACTION_KINDS = ("open", "close", "move")  # a task's first word: pulling a handle vs pushing
OPEN_TOLERANCE = 0.02  # deploy probe (docs/robot.md): opening needs the start this close (x/W, y/H)


def action_table(rows: Sequence[Row], order: Sequence[str]) -> Table:
    """Successes per method by what the task asks (open, close, move), over Tables 1 and 2.

    Opening needs a grasp on a handle; closing and moving succeed by pushing, which
    forgives a forecast that lands several centimetres off. The two read very differently.
    """
    main = {(c.table, c.name) for c in (*TABLE1, *TABLE2)}
    body = []
    for m in order:
        mine = [r for r in rows if r["method"] == m and (r["table"], r["cell"]) in main]
        if not mine:
            continue
        cells = []
        for kind in ACTION_KINDS:
            sel = [r for r in mine if r["task"].split("_", 1)[0] == kind]
            cells.append(fmt_interval(wilson(sum(r["success"] == "1" for r in sel), len(sel))))
        body.append((m, *cells))
    return Table(
        "Success by what the task asks (Tables 1 and 2 pooled)",
        ("Method", "Open (pull a handle)", "Close (push)", "Move (bowl or veggies)"),
        tuple(body),
        ("How far may a perfect forecast be off? `scripts/deploy_probe.py --start-offsets` measured it: "
         f"opening needs the start within about {OPEN_TOLERANCE:g} of the image (x/W, y/H), closing survives 0.08 "
         "(docs/robot.md).",),
    )


def diagnosis_table(metrics: Mapping[str, Mapping[str, Any]]) -> Table | None:
    """Per variant, the two forecasting figures that decide the trials: how far the start
    lands (against what opening tolerates) and whether a goal model reads goal images it
    has not seen. From evaluate's metrics.json; None when no variant has them.
    """
    def num(v: Any) -> str:
        return f"{float(v):.3f}" if isinstance(v, (int, float)) else "–"

    body = []
    for variant in sorted(metrics):
        m = metrics[variant]
        model = m.get("methods", {}).get("model", {}).get("overall", {})
        if not model:
            continue
        hf = (m.get("hand_free_start") or {}).get("hand_free", {}).get("start_mean")
        cells = [variant, num(model.get("start_mean")), num(hf)]
        for split in ("training", "validation"):
            ab = (m.get("goal_ablation") or {}).get(split)
            if ab:
                own, other = ab["own_goal"]["ade_mean"], ab["other_goal"]["ade_mean"]
                gain = 100 * (other - own) / other if other else 0.0
                cells.append(f"{own:.3f} vs {other:.3f} ({gain:.0f}% better)")
            else:
                cells.append("–")
        body.append(tuple(cells))
    if not body:
        return None
    return Table(
        "Why the learned policies push things but rarely open them or move them to a goal",
        ("Variant", "Start error, validation clips", "Start error, hand-free first frames",
         "Mean ADE, own goal vs another clip's: training clips", "… validation clips"),
        tuple(body),
        (f"Opening a handle needs the start within about {OPEN_TOLERANCE:g} of the image (x/W, y/H; the deploy "
         "probe, docs/robot.md); pushing a drawer or door shut survives 0.08. The start errors above are "
         "evaluate's, in the same unit. A goal model that does much better with its own goal image on the "
         "clips it was trained on, but hardly on new clips, learned those goals rather than how to read one: "
         "its moves in Table 2 then go where its training moves went, not where the goal image shows "
         "(the wrong-goal failures above).",),
    )


def door_angles(rows: Sequence[Row], method: str, key: str = "hinge") -> list[tuple[float, float]]:
    """(initial, final) door angles (rad) of ``method``'s Table-1 door trials that started closed.

    Those are the ``open_door`` trials: the robot world starts them closed (the
    paper's door analysis: "when a closed door is placed in the scene").
    """
    out = []
    for r in rows:
        if r["method"] == method and r["table"] == "table1" and r["cell"] == "door" and r["task"] == "open_door":
            init, fin = state(r, "initial"), state(r, "final")
            if key in init and key in fin:
                out.append((float(init[key]), float(fin[key])))
    return out


@dataclass(frozen=True)
class Comparison:
    """A paired comparison of ``method`` against ``baseline`` on their shared trials."""

    method: str
    baseline: str
    n_pairs: int
    method_successes: int
    baseline_successes: int
    p_value: float
    cells_separated: int
    cells: int


def paired_comparison(rows: Sequence[Row], method: str, baseline: str, cells: Sequence[Cell]) -> Comparison:
    """Exact one-sided McNemar test (method better) over trials paired by (cell, index, seed)."""
    def outcomes(m: str) -> dict[tuple[str, str, str, str], bool]:
        return {
            (r["table"], r["cell"], r["index"], r["seed"]): r["success"] == "1"
            for r in rows
            if r["method"] == m and any(r["table"] == c.table and r["cell"] == c.name for c in cells)
        }

    a, b = outcomes(method), outcomes(baseline)
    shared = sorted(set(a) & set(b))
    test = mcnemar_exact([a[k] for k in shared], [b[k] for k in shared], alternative="greater")
    sep = 0
    n_cells = 0
    for c in cells:
        ia, ib = count_cell(rows, method, c), count_cell(rows, baseline, c)
        if ia.n and ib.n:
            n_cells += 1
            sep += intervals_separated(ia, ib) and ia.rate > ib.rate
    return Comparison(
        method, baseline, len(shared), sum(a[k] for k in shared), sum(b[k] for k in shared), test.p_value, sep, n_cells
    )


# (method, baseline, cells): every learned method against random, and the study's own claims —
# full data beats less data, the goal model beats scene flow, reading the image beats never seeing
# one (the blind ablation); and the grasp-refinement ablation.
COMPARISONS: tuple[tuple[str, str, tuple[Cell, ...]], ...] = (
    ("uncond", "random", TABLE1), ("uncond-30", "random", TABLE1), ("goal", "random", TABLE2),
    ("goal-30", "random", TABLE2), ("scene_flow", "random", TABLE2), ("blind", "random", (*TABLE1, *TABLE2)),
    ("oracle", "random", (*TABLE1, *TABLE2)),
    ("uncond", "uncond-30", TABLE1), ("goal", "goal-30", TABLE2), ("goal", "scene_flow", TABLE2),
    ("uncond", "blind", TABLE1), ("goal", "blind", TABLE2),
    ("uncond-refined", "uncond", TABLE1), ("goal-refined", "goal", TABLE2),
)
# Each method against the random baseline on the cells of the table it is scored in (the headline).
RANDOM_COMPARISONS: tuple[tuple[str, tuple[Cell, ...]], ...] = tuple(
    (m, cells) for m, base, cells in COMPARISONS if base == "random")


def comparison_table(rows: Sequence[Row]) -> Table:
    """Every method against the random baseline, and the study's claims, paired on shared seeds."""
    header = ("Method", "vs", "Paired trials", "Method k", "Baseline k", "McNemar p (one-sided)", "Cells with separated intervals")
    body = []
    for m, base, cells in COMPARISONS:
        c = paired_comparison(rows, m, base, cells)
        if c.n_pairs == 0:
            continue
        body.append((m, base, str(c.n_pairs), str(c.method_successes), str(c.baseline_successes),
                     fmt_p(c.p_value), f"{c.cells_separated}/{c.cells}"))
    return Table(
        "Paired comparisons: against the random baseline, and the study's claims",
        header,
        tuple(body),
        ("Trials are paired by seed: the same randomized initial state for both methods. "
         "Exact McNemar (sign) test on discordant pairs, alternative: the method succeeds more often.",),
    )


def fmt_p(p: float) -> str:
    """A p-value, the one format of the report: 2 significant digits (``0.042``, ``3.7e-11``).

    The tests are exact, so even a tiny p is printed as computed rather than as ``< 1e-6``.
    """
    return f"{p:.2g}"


def robot_view_table(metrics: Mapping[str, Mapping[str, Any]]) -> Table | None:
    """Per variant, the forecast's first link in the robot's own view (evaluate's ``robot_view``):
    the contact on the trials' first images against a constant and nearest neighbours, the
    rotation at contact. None when no variant has them."""
    body = []
    for variant in sorted(metrics):
        rv = metrics[variant].get("robot_view")
        if not rv:
            continue
        body.append((variant, str(rv["model"]["views"]),
                     *(f"{rv[m]['contact_error']:.3f}" for m in ("model", "constant", "nearest_neighbours")),
                     f"{rv['model']['rotation_error_deg']:.0f}° (constant {rv['constant']['rotation_error_deg']:.0f}°)"))
    if not body:
        return None
    row = next(iter(m["robot_view"]["contact_row"] for m in metrics.values() if m.get("robot_view")))
    return Table(
        "Does the model find the contact in the robot's view?",
        ("Variant", "Trial images", f"Contact error h_{row}: model", "constant", "nearest neighbours",
         "Rotation error at contact"),
        tuple(body),
        (f"The forecast's h_{row} (where a human clip reaches contact) on the first images of the trials "
         "(robot_views: the first trials of every Table 1 cell for unconditioned, Table 2 for goal variants), "
         "against the oracle's grasp, in x/W, y/H, mean over the K samples. The constant is the training "
         "labels' mean contact; it knows nothing of the image. Opening needs about "
         f"{OPEN_TOLERANCE:g} (the deploy probe).",),
    )
