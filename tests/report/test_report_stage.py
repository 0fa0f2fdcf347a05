"""The report stage, run by hand: globbed trials inputs, optional inputs, byte-stable output."""

import json
import math
import re
from pathlib import Path

import pytest

from palmcast.engine import StageContext
from palmcast.report import ReportError
from palmcast.trials.results import read_csv, state
from stages import report as stage

PAPER = Path(__file__).resolve().parents[2] / "data" / "paper_results.yaml"


def _inputs(trials_dirs, tmp_path):
    cal = tmp_path / "calibration"
    cal.mkdir(exist_ok=True)
    (cal / "calibration.json").write_text(json.dumps({"image_size": [320, 240], "figures": {"reprojection_rms_px": 0.12},
                                                      "limits": {"reprojection_rms_px": 0.5}, "gate": {"passed": True}}))
    met = tmp_path / "metrics_uncond"
    met.mkdir(exist_ok=True)
    (met / "metrics.json").write_text(json.dumps({"model": {"overall": {"ade_best": 0.05}}}))
    (met / "metrics.md").write_text("## Forecasting\n\n| method | ade_best |\n|---|---|\n| model | 0.0500 |\n")
    mod = tmp_path / "model_uncond"
    mod.mkdir(exist_ok=True)
    (mod / "loss.csv").write_text("epoch,train_loss,val_loss\n0,2.0,2.1\n1,1.5,1.7\n")
    inputs = {f"trials[{m}]": d for m, d in trials_dirs.items()}
    inputs |= {"paper": PAPER, "calibration": cal, "metrics[uncond]": met, "model[uncond]": mod}
    return inputs


def _run(inputs, out, keys=None, params=None):
    ctx = StageContext("report", {"profile": "smoke"}, inputs, {"report": out}, out.parent, show_progress=False,
                       input_keys=keys or {}, input_params=params or {})
    stage.run(ctx)
    return ctx


def test_report_stage_builds_a_byte_stable_report(trials_dirs, tmp_path):
    inputs = _inputs(trials_dirs, tmp_path)
    _run(inputs, tmp_path / "a")
    _run(inputs, tmp_path / "b")
    text = (tmp_path / "a" / "report.md").read_text()
    for p in (tmp_path / "a").iterdir():
        assert (tmp_path / "b" / p.name).read_bytes() == p.read_bytes(), p.name
    assert "Profile `smoke`" in text and "#### Forecasting" in text and "![training loss](loss_curves.png)" in text
    assert "reprojection_rms_px | 0.12" in text and "open_min = 0.35" in text
    assert "![calibration figures](calibration.png)" in text
    assert "numpy" in text and not re.search(r"\d\d:\d\d:\d\d", text)  # versions, no clock times
    # The door analysis recounts the open-door rows of Table 1.
    rows = read_csv(trials_dirs["uncond"] / "trials.csv")
    pairs = [(state(r, "initial")["hinge"], state(r, "final")["hinge"]) for r in rows
             if r["cell"] == "door" and r["task"] == "open_door"]
    opened = sum(math.degrees(f - i) > 5 for i, f in pairs)
    assert f"{opened}/{len(pairs)} trials of the unconditioned model from a closed door" in text


def test_report_stage_needs_trials_and_paper(trials_dirs, tmp_path):
    with pytest.raises(ReportError, match="no trials"):
        _run({"paper": PAPER}, tmp_path / "x")
    with pytest.raises(ReportError, match="'paper'"):
        _run({f"trials[{m}]": d for m, d in trials_dirs.items()}, tmp_path / "y")


def test_the_report_says_which_epoch_each_model_kept(trials_dirs, tmp_path):
    inputs = _inputs(trials_dirs, tmp_path)
    (inputs["model[uncond]"] / "config.json").write_text(json.dumps(
        {"train": {"epochs": 2, "select": "best_val"}, "selected_epoch": 1}))
    goal = tmp_path / "model_goal"
    goal.mkdir()
    (goal / "loss.csv").write_text("epoch,train_loss,val_loss\n1,2.0,2.1\n2,1.5,1.7\n")
    (goal / "config.json").write_text(json.dumps({"train": {"epochs": 2}}))  # trained before `select`: its last
    _run(inputs | {"model[goal]": goal}, tmp_path / "r")
    text = (tmp_path / "r" / "report.md").read_text()
    assert ("_Weights kept (`train.select`; circles in the figure): goal epoch 2 of 2 (the last epoch); "
            "uncond epoch 1 of 2 (the lowest validation loss)._") in text


def test_report_takes_keys_and_deploy_params_from_the_engine(trials_dirs, tmp_path):
    # The engine hands the stage its inputs' store keys and upstream params; the stage parses no store path.
    inputs = _inputs(trials_dirs, tmp_path)
    keys = {f"trials[{m}]": f"{m[:2]}12cd34ef56" for m in trials_dirs}
    params = {f"trials[{m}]": {"execute": {"depth_rule": "surface", "surface_rows": 3, "grasp_at": "reach"}}
              for m in trials_dirs}
    _run(inputs, tmp_path / "out", keys, params)
    text = (tmp_path / "out" / "report.md").read_text()
    assert all(k in text for k in keys.values())
    assert "depth rule `surface` (the palm touches the depth image's surface at one of the first 3 rows" in text
    assert "the gripper closes at the first waypoint that comes within grasp distance" in text
    _run(inputs, tmp_path / "external")  # no keys: every input reads as external, no deploy line invented
    assert "(external)" in (tmp_path / "external" / "report.md").read_text()


def test_deploy_difference_follows_the_params():
    from palmcast.report.render import deploy_difference

    assert deploy_difference(None) == []
    (line,) = deploy_difference({})  # the deploy defaults (ExecuteParams): the study's setting
    assert "depth rule `surface`" in line and "one of the first 3 rows" in line
    assert "closes at the first waypoint that comes within grasp distance" in line
    (line,) = deploy_difference({"depth_rule": "depth", "grasp_at": "first"})
    assert "depth rule `depth`" in line and "closes only at the first waypoint" in line
    (line,) = deploy_difference({"depth_rule": "table"})
    assert "the paper's rule" in line


def test_the_localisation_gate_is_in_the_report(trials_dirs, tmp_path):
    inputs = _inputs(trials_dirs, tmp_path)
    gate = tmp_path / "gate"
    gate.mkdir()
    (gate / "gate.md").write_text("Localisation gate: FAILS (probe 0.182 against the best constant's 0.118)\n")
    _run({**inputs, "localisation": gate}, tmp_path / "with")
    _run(inputs, tmp_path / "without")
    assert "Localisation gate: FAILS (probe 0.182" in (tmp_path / "with" / "report.md").read_text()
    assert "Localisation gate" not in (tmp_path / "without" / "report.md").read_text()
