"""The ten tasks: which object and part they act on, and their EPIC-KITCHENS-100 narration and classes.

Verb and noun class ids are EPIC-KITCHENS-100's own (``EPIC_100_verb_classes.csv``
and ``EPIC_100_noun_classes.csv`` of epic-kitchens/epic-kitchens-100-annotations):
verbs ``open`` 3, ``close`` 4, ``move`` 11; nouns ``cupboard`` 3 (its instances
include ``door:cupboard``), ``bowl`` 7, ``drawer`` 8, ``board:chopping`` 18,
``oven`` 46 (instances include ``door:oven``), ``vegetable`` 94. As in EPIC, the
``noun`` column holds the class key and the narration is free text ("open top
drawer"), so the top/bottom distinction lives in the narration.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["NOUN_CLASSES", "TASKS", "TASK_IDS", "VERB_CLASSES", "Task", "task"]

VERB_CLASSES: dict[str, int] = {"open": 3, "close": 4, "move": 11}
NOUN_CLASSES: dict[str, int] = {
    "cupboard": 3,
    "bowl": 7,
    "drawer": 8,
    "board:chopping": 18,
    "oven": 46,
    "vegetable": 94,
}


@dataclass(frozen=True)
class Task:
    """One task: object kind, the articulation it changes (None for bowl/veggies), goal, EPIC labels."""

    id: str
    kind: str
    part: str | None
    opens: bool | None
    narration: str
    verb: str
    noun: str
    all_nouns: tuple[str, ...]

    @property
    def verb_class(self) -> int:
        return VERB_CLASSES[self.verb]

    @property
    def noun_class(self) -> int:
        return NOUN_CLASSES[self.noun]

    @property
    def all_noun_classes(self) -> tuple[int, ...]:
        return tuple(NOUN_CLASSES[n] for n in self.all_nouns)


TASKS: tuple[Task, ...] = (
    Task(
        "open_top_drawer", "drawers", "top", True, "open top drawer", "open", "drawer", ("drawer",)
    ),
    Task(
        "close_top_drawer",
        "drawers",
        "top",
        False,
        "close top drawer",
        "close",
        "drawer",
        ("drawer",),
    ),
    Task(
        "open_bottom_drawer",
        "drawers",
        "bottom",
        True,
        "open bottom drawer",
        "open",
        "drawer",
        ("drawer",),
    ),
    Task(
        "close_bottom_drawer",
        "drawers",
        "bottom",
        False,
        "close bottom drawer",
        "close",
        "drawer",
        ("drawer",),
    ),
    Task(
        "open_door", "door", "hinge", True, "open cupboard door", "open", "cupboard", ("cupboard",)
    ),
    Task(
        "close_door",
        "door",
        "hinge",
        False,
        "close cupboard door",
        "close",
        "cupboard",
        ("cupboard",),
    ),
    Task("open_toaster", "toaster", "hinge", True, "open toaster oven", "open", "oven", ("oven",)),
    Task(
        "close_toaster", "toaster", "hinge", False, "close toaster oven", "close", "oven", ("oven",)
    ),
    Task("move_bowl", "bowl", None, None, "move bowl", "move", "bowl", ("bowl",)),
    Task(
        "move_veggies",
        "veggies",
        None,
        None,
        "move vegetables",
        "move",
        "vegetable",
        ("vegetable", "board:chopping"),
    ),
)
TASK_IDS: tuple[str, ...] = tuple(t.id for t in TASKS)
_BY_ID = {t.id: t for t in TASKS}


def task(task_id: str) -> Task:
    """The :class:`Task` with this id."""
    try:
        return _BY_ID[task_id]
    except KeyError:
        from palmcast.synth.errors import SynthError

        raise SynthError(
            f"vocabulary.py: unknown task {task_id!r}; valid: {', '.join(TASK_IDS)}"
        ) from None
