"""Asking for other recordings never touches the trials: their params (and so their keys) stay."""

from pathlib import Path

from palmcast.engine.project import Project

REPO = Path(__file__).resolve().parents[2]


def test_recording_params_are_not_part_of_the_trials_params():
    project = Project.open(REPO)
    for profile in ("smoke", "tiny"):
        a = project.plan(profile)
        b = project.plan(profile, ["recordings.index=1", "recordings.camera_every=5", "recordings.cells=[table1/door]"])
        trials = [n for n in a.instances if n.startswith("trials[")]
        assert trials and all(a.instances[n].params == b.instances[n].params for n in trials)
        recs = [n for n in a.instances if n.startswith("recordings[")]
        assert recs and all(a.instances[n].params != b.instances[n].params for n in recs)
        assert all("record" not in a.instances[n].params for n in trials)
