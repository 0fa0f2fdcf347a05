"""The smoke world's narrated tasks are exactly the study's ten tasks (palmcast/tasks.py)."""

from palmcast.synth.vocabulary import TASK_IDS
from palmcast.tasks import TASKS


def test_synth_vocabulary_matches_the_study_tasks() -> None:
    assert TASK_IDS == TASKS
