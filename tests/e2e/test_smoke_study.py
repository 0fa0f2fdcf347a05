"""End to end: the whole study (profile `tiny`, a reduced smoke study) from an empty store,
then a no-op rerun and a one-parameter rerun, through the real CLI in a copy of the repo."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from filelock import FileLock

from tests.e2e.tiny_study import MODEL_VARIANTS, built, palmcast, run_json

# a hang guard, not a speed check: the first test's setup builds the whole study (5 min on an idle
# CI machine, over 20 on one shared with other jobs)
pytestmark = [pytest.mark.slow, pytest.mark.timeout(3600)]
# The study is built once per session (tests/e2e/conftest.py); the tests that build more than a
# no-op run in their own copy of it, so they need not wait for one another and the shared study
# stays the first run's (the Ray test compares against it).


def test_first_run_builds_every_stage_and_publishes_the_report(study: tuple[Path, dict]) -> None:
    root, first = study
    assert first["status"] == "ok"
    stages = set(first["stages"])
    assert {"synthesize", "clip", "labels", "features", "calibrate", "report"} <= stages
    assert {"corpus", "pretrain", "chain"} <= stages  # the world backbone and its localisation chain
    assert {f"train[{v}]" for v in MODEL_VARIANTS} <= stages
    assert built(first) == stages  # an empty store: everything is built
    report = (root / "reports" / "tiny" / "report.md").read_text()
    for heading in ("Table 1", "Table 2", "Table 3", "The world backbone", "The localisation chain"):
        assert heading in report
    assert list((root / "reports" / "tiny").glob("forecast_*.png"))  # evaluate drew samples over frames
    proc = palmcast(root, "verify")
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_second_run_is_a_no_op(study: tuple[Path, dict]) -> None:
    root, _ = study
    with FileLock(str(root) + ".rerun.lock"):  # never beside the one-parameter rerun
        again = run_json(root)
    assert built(again) == set()
    assert all(st["action"] == "reused" for st in again["stages"].values())


def test_one_training_parameter_reruns_exactly_its_dependants(study_copy: tuple[Path, dict]) -> None:
    root, first = study_copy
    dry = palmcast(root, "run", "--profile", "tiny", "--set", "train.train.epochs=2", "--dry-run", "--json")
    assert dry.returncode == 0, dry.stderr
    latest = (root / "artifacts" / "latest" / "tiny.json").read_text()
    changed = run_json(root, "--set", "train.train.epochs=2")
    assert (root / "artifacts" / "latest" / "tiny.json").read_text() == latest  # a named run: tiny+train.epochs=2
    assert changed["name"] == "tiny+train.epochs=2" and (root / "reports" / "tiny+train.epochs=2" / "report.md").is_file()
    expected = ({f"train[{v}]" for v in MODEL_VARIANTS} | {f"evaluate[{v}]" for v in MODEL_VARIANTS}
                | {f"trials[{v}]" for v in MODEL_VARIANTS} | {"report"}
                | {"recordings[uncond]", "recordings[goal]"}  # the replays read the models too
                | {"trials[uncond-refined]", "trials[goal-refined]"})  # the ablations deploy the same models
    assert built(changed) == expected
    assert {n for n, st in json.loads(dry.stdout)["stages"].items() if st["action"] != "reused"} == expected


def test_a_seed_sweep_shares_the_upstream_and_leaves_the_profile_alone(study_copy: tuple[Path, dict]) -> None:
    root, _ = study_copy
    targets = ["evaluate[uncond]", "trials[uncond]"]
    latest_before = (root / "artifacts" / "latest" / "tiny.json").read_text()
    report_before = (root / "reports" / "tiny" / "report.md").read_text()
    proc = palmcast(root, "run", "--profile", "tiny", "-j", "2", "-q", "--name", "e2e-seeds",
                    "--sweep", "train.train.seed=0,1", "--json", *targets)
    assert proc.returncode == 0, proc.stderr[-3000:]
    cmp = json.loads(proc.stdout)
    records = {p["name"]: json.loads((root / "runs" / f"{p['run']}.json").read_text()) for p in cmp["points"]}
    diff = palmcast(root, "diff", "e2e-seeds+train.seed=0", "e2e-seeds+train.seed=1", "--json")
    bad = palmcast(root, "run", "--profile", "tiny", "--sweep", "train.train.seed=0,x", *targets)
    assert (root / "artifacts" / "latest" / "tiny.json").read_text() == latest_before
    assert (root / "reports" / "tiny" / "report.md").read_text() == report_before
    seed0, seed1 = records["e2e-seeds+train.seed=0"], records["e2e-seeds+train.seed=1"]
    assert built(seed0) == set()  # seed 0 is the profile's own setting: every artifact is the study's
    assert built(seed1) == {"train[uncond]", "evaluate[uncond]", "trials[uncond]"}  # the upstream is shared
    for name in ("synthesize", "clip", "labels", "features", "calibrate"):
        assert seed0["stages"][name]["key"] == seed1["stages"][name]["key"]
    rate = cmp["groups"][0]["metrics"]["trials[uncond]: all (k/n)"]
    trials = json.loads(palmcast(root, "show", "trials[uncond]", "--profile", "tiny", "--json").stdout)
    rows = (root / trials["trials[uncond]"]["outputs"]["trials"] / "trials.csv").read_text().splitlines()[1:]
    assert rate["values"][0] == [sum(int(r.split(",")[6]) for r in rows), len(rows)]  # seed 0 = a recount
    assert rate["min"] <= rate["mean"] <= rate["max"] and "| mean | min–max |" in (root / "reports/e2e-seeds/sweep.md").read_text()
    assert [p["status"] for p in cmp["points"]] == ["ok", "ok"]
    assert diff.returncode == 0 and [p["parameter"] for p in json.loads(diff.stdout)["params"]] == ["train.train.seed"]
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        "palmcast: --sweep train.train.seed: expected int >= 0, got 'x' (str)"]  # the swept value is blamed on --sweep (issue 35)


def test_a_sweep_builds_its_shared_upstream_once_and_a_failing_point_leaves_the_other_published(
        study: tuple[Path, dict]) -> None:
    """Both points need a calibration the study does not have (views=9): built once, by the first
    point. n_heads=3 does not divide d_model=64, so that point's train fails; the other point
    (n_heads=4, the study's model) goes on without -k, deploys its model and publishes."""
    root, _ = study
    with FileLock(str(root) + ".rerun.lock"):
        proc = palmcast(root, "run", "--profile", "tiny", "-j", "2", "-q", "--name", "e2e-fail", "--json",
                        "--set", "calibrate.views=9", "--sweep", "train.model.n_heads=4,3", "trials[uncond]")
    assert proc.returncode == 1, proc.stderr[-3000:]
    cmp = json.loads(proc.stdout)
    good, bad = (json.loads((root / "runs" / f"{p['run']}.json").read_text()) for p in cmp["points"])
    assert (good["name"], good["status"], bad["name"], bad["status"]) == (
        "e2e-fail+n_heads=4", "ok", "e2e-fail+n_heads=3", "failed")
    assert "palmcast: stage train[uncond] (in 'e2e-fail+n_heads=3') failed:" in proc.stderr
    assert (good["stages"]["calibrate"]["action"], bad["stages"]["calibrate"]["action"]) == ("built", "reused")
    assert good["stages"]["calibrate"]["key"] == bad["stages"]["calibrate"]["key"]
    assert built(good) == {"calibrate", "trials[uncond]"}  # its model is the study's
    assert built(bad) == set() and bad["stages"]["trials[uncond]"]["action"] == "skipped"
    for rec in (good, bad):  # every other stage is the study's own artifact
        assert all(a["action"] == "reused" for n, a in rec["stages"].items() if n not in ("calibrate", "trials[uncond]", "train[uncond]"))
    assert (root / "artifacts" / "latest" / "e2e-fail+n_heads=4" / "trials[uncond]").is_dir()
    assert [p["status"] for p in cmp["points"]] == ["ok", "failed"]
    assert "| e2e-fail+n_heads=3 |" in (root / "reports/e2e-fail/sweep.md").read_text()
