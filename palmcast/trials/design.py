"""The trial plan: methods, the paper's table cells, paired seeds, the results schema.

Pure Python (no simulator): the report reads the same definitions to lay out
the paper's tables, so the plan and the tables can never disagree.

A *cell* is one entry of one of the paper's tables (e.g. Table 2, "open drawer").
Trial ``i`` of a cell has the same seed — hence the same randomized initial
state — for every method that runs that cell: comparisons are paired.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from palmcast.tasks import OBJECTS, TASK_OBJECT, TASKS  # noqa: F401 (part of the plan's public names)
from palmcast.trials.errors import TrialsError

# Model variants (train[v]) and the baselines.
MODEL_METHODS: tuple[str, ...] = ("uncond", "goal", "uncond-30", "goal-30", "blind")
# Ablations: the same policy deployed another way (their params in pipeline.yaml say how), on the
# same paired seeds as the method they ablate; rows carry the ablation's own name.
ABLATIONS: dict[str, str] = {"uncond-refined": "uncond", "goal-refined": "goal"}
METHODS: tuple[str, ...] = (*MODEL_METHODS, *ABLATIONS, "scene_flow", "random", "oracle")
GOAL_METHODS: frozenset[str] = frozenset({"goal", "goal-30", "goal-refined", "scene_flow"})

# Scene presets: "task" is the ordinary randomized initial state of a task;
# "drawers_half" is Table 3's scene: top drawer closed, bottom drawer half open.
SCENE_TASK = "task"
SCENE_DRAWERS_HALF = "drawers_half"


@dataclass(frozen=True)
class Cell:
    """One cell of the paper's tables.

    ``tasks`` cycle over the cell's trials (trial i runs ``tasks[i % len]``): a
    task fixes the initial state (e.g. open_door starts closed or half open) and,
    for goal-conditioned methods, the goal. ``criterion`` is ``change`` (Table 1:
    any plausible state change of the object) or ``goal`` (reach the task's goal).
    """

    table: str
    name: str
    tasks: tuple[str, ...]
    criterion: str
    scene: str = SCENE_TASK

    @property
    def key(self) -> str:
        """``table/name``, unique over the plan."""
        return f"{self.table}/{self.name}"


TABLE1: tuple[Cell, ...] = (
    Cell("table1", "drawer", ("open_top_drawer", "close_top_drawer", "open_bottom_drawer", "close_bottom_drawer"), "change"),
    Cell("table1", "door", ("open_door", "close_door"), "change"),
    Cell("table1", "toaster", ("open_toaster", "close_toaster"), "change"),
    Cell("table1", "bowl", ("move_bowl",), "change"),
    Cell("table1", "veggies", ("move_veggies",), "change"),
)
TABLE2: tuple[Cell, ...] = (
    Cell("table2", "open_drawer", ("open_top_drawer", "open_bottom_drawer"), "goal"),
    Cell("table2", "open_door", ("open_door",), "goal"),
    Cell("table2", "close_drawer", ("close_top_drawer", "close_bottom_drawer"), "goal"),
    Cell("table2", "close_door", ("close_door",), "goal"),
    Cell("table2", "move_bowl", ("move_bowl",), "goal"),
    Cell("table2", "move_veggies", ("move_veggies",), "goal"),
)
# Table 3: the same scene for every trial; the unconditional model gets no goal
# and is scored by the configuration it reaches; the goal model gets one goal per cell.
TABLE3_UNCOND = Cell("table3", "uncond", ("open_top_drawer",), "change", SCENE_DRAWERS_HALF)
TABLE3_GOAL: tuple[Cell, ...] = (
    Cell("table3", "top_open", ("open_top_drawer",), "goal", SCENE_DRAWERS_HALF),
    Cell("table3", "bottom_open", ("open_bottom_drawer",), "goal", SCENE_DRAWERS_HALF),
    Cell("table3", "bottom_close", ("close_bottom_drawer",), "goal", SCENE_DRAWERS_HALF),
)
# Table 3's columns: the configuration reached, as the task whose success holds.
TABLE3_CONFIGS: dict[str, str] = {
    "top_open": "open_top_drawer",
    "bottom_open": "open_bottom_drawer",
    "bottom_close": "close_bottom_drawer",
}

SUITES: dict[str, tuple[Cell, ...]] = {
    "table1": TABLE1,
    "table2": TABLE2,
    "table3_uncond": (TABLE3_UNCOND,),
    "table3_goal": TABLE3_GOAL,
}
# Which suites each method runs by default: the paper's rows, plus the random
# baseline and the oracle on Tables 1 and 2 for paired comparisons.
DEFAULT_METHOD_SUITES: dict[str, tuple[str, ...]] = {
    "uncond": ("table1", "table3_uncond"),
    "uncond-30": ("table1",),
    "uncond-refined": ("table1",),
    "goal": ("table2", "table3_goal"),
    "goal-refined": ("table2",),
    "goal-30": ("table2",),
    "blind": ("table1", "table2"),  # what Tables 1 and 2 owe to the image: the same model, never shown one
    "scene_flow": ("table2",),
    "random": ("table1", "table2"),
    "oracle": ("table1", "table2"),
}


@dataclass(frozen=True)
class TrialSpec:
    """One trial to run: the cell, its index in the cell, the task, the seed."""

    cell: Cell
    index: int
    task: str
    seed: int

    @property
    def uses_goal(self) -> bool:
        """Whether the cell gives the policy a goal (a goal-criterion cell)."""
        return self.cell.criterion == "goal"


def trial_seed(base_seed: int, cell: Cell, index: int) -> int:
    """The seed of trial ``index`` of ``cell``: a 31-bit digest of (base seed, cell, index).

    It does not depend on the method, so all methods see the same initial states.
    """
    digest = hashlib.sha256(f"palmcast-trial/{base_seed}/{cell.key}/{index}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


def policy_of(method: str) -> str:
    """The method whose policy a trials method runs (an ablation runs its base method's)."""
    return ABLATIONS.get(method, method)


def check_method(method: str) -> str:
    """Return ``method`` if it is known; raise otherwise."""
    if method not in METHODS:
        raise TrialsError(f"unknown method {method!r}; valid methods: {', '.join(METHODS)}")
    return method


def plan(
    method: str,
    trials_per_cell: int,
    table3_trials: int,
    base_seed: int = 0,
    suites: Sequence[str] | None = None,
) -> list[TrialSpec]:
    """Every trial ``method`` runs, in a fixed order (suite, cell, index)."""
    check_method(method)
    if trials_per_cell < 1 or table3_trials < 1:
        raise TrialsError(
            f"trials per cell must be >= 1, got trials_per_cell={trials_per_cell}, table3_trials={table3_trials}"
        )
    chosen = tuple(suites) if suites is not None else DEFAULT_METHOD_SUITES[method]
    for s in chosen:
        if s not in SUITES:
            raise TrialsError(f"unknown suite {s!r}; valid suites: {', '.join(SUITES)}")
    specs: list[TrialSpec] = []
    for s in chosen:
        n = table3_trials if s.startswith("table3") else trials_per_cell
        for cell in SUITES[s]:
            for i in range(n):
                specs.append(TrialSpec(cell, i, cell.tasks[i % len(cell.tasks)], trial_seed(base_seed, cell, i)))
    return specs


def cell_by_key(key: str) -> Cell:
    """The cell named ``table/name``."""
    for cells in SUITES.values():
        for c in cells:
            if c.key == key:
                return c
    valid = ", ".join(c.key for cells in SUITES.values() for c in cells)
    raise TrialsError(f"unknown cell {key!r}; valid cells: {valid}")


# The results table: one row per trial, byte-stable (no timings).
COLUMNS: tuple[str, ...] = (
    "method",
    "table",
    "cell",
    "index",
    "task",
    "seed",
    "success",
    "failure_mode",
    "outcome",
    "initial_state",
    "final_state",
)
FAILURE_MODES: tuple[str, ...] = ("no_contact", "stuck", "wrong_goal")


def check_row(row: Mapping[str, str]) -> None:
    """Raise unless ``row`` (strings, as read from trials.csv) is a valid results row."""
    missing = [c for c in COLUMNS if c not in row]
    if missing:
        raise TrialsError(f"trials row lacks columns {missing}; columns are {list(COLUMNS)}")
    if row["success"] not in ("0", "1"):
        raise TrialsError(f"trials row success={row['success']!r}; valid: '0', '1'")
    fm = row["failure_mode"]
    if row["success"] == "1" and fm:
        raise TrialsError(f"trials row is a success with failure_mode={fm!r}; successes have none")
    if row["success"] == "0" and fm not in FAILURE_MODES:
        raise TrialsError(f"trials row failure_mode={fm!r}; valid: {', '.join(FAILURE_MODES)}")
    if row["task"] not in TASKS:
        raise TrialsError(f"trials row task={row['task']!r}; valid: {', '.join(TASKS)}")
