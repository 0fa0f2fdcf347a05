"""``run --sweep`` as one plan: the points' units merged by key and run together under ``-j``.

The shared upstream is built once and each distinct unit once (counted from the stages'
own log and from the points' run records); the points' own units run side by side (a
rendezvous between two points' stages that only completes if both run at once); a
failure in one point is reported and the other points still publish; concurrent sweeps
build each key once; Ctrl-C stops every point. No assertion depends on a duration.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from engine_helpers import cli, counts, env, write

# mid waits (at most a minute: a deadlock guard, not a timing) until the other point's mid
# has started too; it can only succeed when both points' mids run at the same time
RENDEZVOUS_MID = """
import os, time
from lib.count import count
from lib.util import tag

def run(ctx):
    count("mid")
    root = os.environ["PALMCAST_ROOT"]
    m = ctx.params["m"]
    open(os.path.join(root, f"arrived-{m}"), "w").close()
    other = os.path.join(root, f"arrived-{3 - m}")
    for _ in range(1200):
        if os.path.exists(other):
            break
        time.sleep(0.05)
    else:
        raise RuntimeError(f"mid m={m}: the other point's mid never started alongside")
    ctx.outputs["out"].write_text(tag(ctx.inputs["x"].read_text()) + str(m))
"""

FAILING_LEAF = """
from lib.count import count

def run(ctx):
    count("leaf")
    src = ctx.inputs["x"].read_text()
    if src.endswith("2"):
        raise RuntimeError("leaf refuses m=2")
    ctx.outputs["out"].write_text(src + str(ctx.params["k"]))
"""

FAILING_GEN = """
from lib.count import count

def run(ctx):
    count("gen")
    raise RuntimeError("gen is broken")
"""

# mid holds its build open until the test lets it go (or a minute passes): Ctrl-C arrives mid-build
HOLDING_MID = """
import os, time
from lib.count import count

def run(ctx):
    count("mid")
    for _ in range(1200):
        if os.path.exists(os.path.join(os.environ["PALMCAST_ROOT"], "release")):
            break
        time.sleep(0.05)
    ctx.outputs["out"].write_text(ctx.inputs["x"].read_text() + str(ctx.params["m"]))
"""

POINTS = ("smoke-sweep+m=1", "smoke-sweep+m=2")
SHARED = ("gen", "side", "shardy")
OWN = ("mid", "leaf", "fan[a]", "fan[b]")


@pytest.fixture
def fresh(proj: Path) -> Path:
    """The base project (tests/engine/conftest.py) with an empty store."""
    import shutil

    for d in ("artifacts", "runs", ".palmcast", "reports"):
        shutil.rmtree(proj / d, ignore_errors=True)
    return proj


def records(root: Path) -> dict[str, dict]:
    """The points' run records by name (each point has exactly one)."""
    out: dict[str, dict] = {}
    for p in sorted((root / "runs").glob("*.json")):
        rec = json.loads(p.read_text())
        assert rec["name"] not in out, f"two records for {rec['name']}"
        out[rec["name"]] = rec
    return out


def test_a_two_point_sweep_builds_the_shared_upstream_once_and_each_distinct_unit_once(fresh):
    write(fresh, "stages/mid.py", RENDEZVOUS_MID)  # the two points' mids must run side by side
    code, out, err = cli(fresh, "run", "-q", "-j", "2", "--sweep", "mid.m=1,2")
    assert code == 0, err
    c = counts(fresh)
    assert (c["gen"], c["side"], c["shardy#0"], c["shardy#1"], c["shardy#merge"]) == (1, 1, 1, 1, 1)
    assert all(c[s] == 2 for s in OWN), c  # once per point
    recs = records(fresh)
    assert set(recs) == set(POINTS) and all(r["status"] == "ok" for r in recs.values())
    assert len({r["id"] for r in recs.values()}) == 2
    for s in SHARED:  # built by one point, reused by the other, one artifact
        actions = sorted(r["stages"][s]["action"] for r in recs.values())
        assert actions == ["built", "reused"], (s, actions)
        assert len({r["stages"][s]["key"] for r in recs.values()}) == 1
    second = recs[POINTS[1]]["stages"]["gen"]
    assert second["action"] == "reused" and second["reason"] == f"built for '{POINTS[0]}' in this sweep"
    for s in OWN:
        assert all(r["stages"][s]["action"] == "built" for r in recs.values())
        assert len({r["stages"][s]["key"] for r in recs.values()}) == 2
    for name in POINTS:  # each point published under its own name
        latest = json.loads((fresh / "artifacts/latest" / f"{name}.json").read_text())
        assert latest["mid"]["key"] == recs[name]["stages"]["mid"]["key"]
        assert (fresh / "artifacts/latest" / name / "mid" / "out").read_text().endswith(name[-1])
    cmp = json.loads((fresh / "reports/smoke-sweep/sweep.json").read_text())
    assert [(p["name"], p["status"], p["run"]) for p in cmp["points"]] == [(n, "ok", recs[n]["id"]) for n in POINTS]
    assert (fresh / "reports/smoke-sweep/sweep.md").is_file()
    assert not (fresh / "artifacts/latest/smoke.json").exists()  # the profile's own latest untouched


def test_a_sweep_of_cached_points_builds_nothing(fresh):
    assert cli(fresh, "run", "-q", "-j", "2", "--sweep", "mid.m=1,2")[0] == 0
    (fresh / "counts.log").unlink()
    code, out, err = cli(fresh, "run", "-j", "2", "--sweep", "mid.m=1,2")
    assert code == 0, err
    assert not counts(fresh)
    assert "== smoke-sweep+m=1: 0 units to run" in out and "== smoke-sweep+m=2: 0 units to run" in out


@pytest.mark.parametrize("keep_going", [False, True], ids=["stop", "keep-going"])
def test_a_failing_point_is_reported_and_the_other_point_still_publishes(fresh, keep_going):
    write(fresh, "stages/leaf.py", FAILING_LEAF)
    flags = ["-k"] if keep_going else []
    code, out, err = cli(fresh, "run", "-q", "-j", "1", *flags, "--sweep", "mid.m=1,2")
    assert code == 1
    assert f"palmcast: stage leaf (in '{POINTS[1]}') failed: RuntimeError: leaf refuses m=2" in err
    recs = records(fresh)
    good, bad = recs[POINTS[0]], recs[POINTS[1]]
    assert good["status"] == "ok" and all(a["action"] in ("built", "reused") for a in good["stages"].values())
    assert (fresh / "artifacts/latest" / POINTS[0] / "leaf" / "out").is_file()
    assert bad["status"] == "failed" and bad["exit_code"] == 1 and bad["stages"]["leaf"]["action"] == "failed"
    assert bad["stages"]["mid"]["action"] == "built"  # what it built before the failure is its own
    # fan does not read leaf: without -k the failed point starts nothing new (as make), with -k it goes on
    fan = {bad["stages"][f"fan[{v}]"]["action"] for v in "ab"}
    assert fan == ({"built"} if keep_going else {"skipped"})
    assert counts(fresh)["fan[a]"] == (2 if keep_going else 1)
    cmp = json.loads((fresh / "reports/smoke-sweep/sweep.json").read_text())
    assert [p["status"] for p in cmp["points"]] == ["ok", "failed"]


def test_a_failure_in_the_shared_upstream_fails_every_point_once(fresh):
    write(fresh, "stages/gen.py", FAILING_GEN)
    code, out, err = cli(fresh, "run", "-q", "-j", "2", "-k", "--sweep", "mid.m=1,2")
    assert code == 1 and counts(fresh)["gen"] == 1  # tried once, not once per point
    recs = records(fresh)
    for name in POINTS:
        assert recs[name]["status"] == "failed" and recs[name]["stages"]["gen"]["action"] == "failed"
        assert recs[name]["stages"]["mid"]["action"] == "skipped"
        assert f"palmcast: stage gen (in '{name}') failed: RuntimeError: gen is broken" in err
    assert recs[POINTS[0]]["stages"]["side"]["action"] == "built"  # -k: what does not read gen is built
    assert recs[POINTS[1]]["stages"]["side"]["action"] == "reused"


def test_two_simultaneous_sweeps_build_each_key_once(fresh):
    args = [sys.executable, "-m", "palmcast.engine", "-C", str(fresh), "run", "-q", "-j", "2", "--sweep", "mid.m=1,2"]
    procs = [subprocess.Popen(args, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    c = counts(fresh)
    assert all(c[s] == 1 for s in ("gen", "side", "shardy#0", "shardy#1", "shardy#merge")), c
    assert all(c[s] == 2 for s in OWN), c
    recs = [json.loads(p.read_text()) for p in (fresh / "runs").glob("*.json")]
    assert len(recs) == 4 and all(r["status"] == "ok" for r in recs)
    for s in (*SHARED, *OWN):  # over all four records, every artifact was built by exactly one
        assert sum(r["stages"][s]["action"] == "built" for r in recs) == (1 if s in SHARED else 2), s


@pytest.mark.slow
@pytest.mark.timeout(240)  # a hang guard, not a measurement
def test_ctrl_c_stops_every_point_and_leaves_no_partial_build(fresh):
    write(fresh, "stages/mid.py", HOLDING_MID)
    proc = subprocess.Popen([sys.executable, "-m", "palmcast.engine", "-C", str(fresh), "run", "-j", "2",
                             "--sweep", "mid.m=1,2"], env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    while counts(fresh).get("mid", 0) < 2:  # rendezvous: both points' mids are building (and hold)
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    assert counts(fresh).get("mid") == 2, "both points' mids should be building"
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate()
    (fresh / "release").touch()
    assert proc.returncode == 130, out + err
    assert err.count("palmcast: interrupted") == 1
    assert not list((fresh / "artifacts" / ".tmp").glob("*"))
    recs = records(fresh)
    assert {r["status"] for r in recs.values()} == {"interrupted"} and set(recs) == set(POINTS)
    assert not list((fresh / "artifacts" / ".leases").glob("*.json"))
    code, _, err = cli(fresh, "run", "-q", "-j", "2", "--sweep", "mid.m=1,2")  # the rerun completes
    assert code == 0, err
