"""Crash safety: SIGKILL at 50+ points (worker hooks and seeded random kills of
the whole run); afterwards nothing incomplete reads as complete, and the next
run completes with the same outputs as an uninterrupted run."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from engine_helpers import cli, env, run, write, write_spec

from palmcast.engine.store import Store
from palmcast.engine.verify import verify_artifact
from palmcast.engine.worker import KILL_POINTS

STAGE = """
import os, time

MARKS = os.path.join(os.environ["PALMCAST_ROOT"], "marks.log")


def _mark(unit, step):
    # before each step, one line (O_APPEND: whole lines); with CRASH_HOLD_AT=N set by a test, the
    # unit that writes the Nth line or later, first, holds there (``held``) until it is killed
    with open(MARKS, "a") as f:
        f.write(f"{unit} {step}\\n")
    hold = os.environ.get("CRASH_HOLD_AT")
    if hold and sum(not ln.endswith(" end\\n") for ln in open(MARKS)) >= int(hold):
        try:
            fd = os.open(MARKS + ".held", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return
        os.write(fd, f"{unit} {step}".encode())
        os.close(fd)
        runner = os.getppid()
        while os.getppid() == runner:  # held; a worker whose runner is gone exits (no orphan spins on)
            time.sleep(0.05)
        os._exit(1)


def run(ctx):
    unit = ctx.name + (f"#{ctx.shard.index}" if ctx.shard is not None else "")
    d = ctx.outputs["out"]
    d.mkdir()
    src = ",".join(sorted(f.name for f in ctx.inputs["x"].iterdir())) if "x" in ctx.inputs else "seed"
    for i in range(ctx.params["files"]):
        _mark(unit, i)
        (d / f"{i}.txt").write_text(f"{src}|{ctx.name}|{i}|" + "z" * 2000)
        time.sleep(ctx.params["sleep"])
    if ctx.shard is not None:
        (d / "shard.txt").write_text(str(ctx.shard.index))
    with open(MARKS, "a") as f:
        f.write(f"{unit} end\\n")

def merge(ctx):
    _mark(ctx.name + "#merge", 0)
    d = ctx.outputs["out"]
    d.mkdir()
    for s in ctx.shard_outputs:
        for f in sorted(s["out"].iterdir()):
            (d / f"{s['out'].parent.name[:6]}-{f.name}").write_bytes(f.read_bytes())
    (d / "n.txt").write_text(str(len(ctx.shard_outputs)))
    with open(MARKS, "a") as f:
        f.write(f"{ctx.name}#merge end\\n")
"""


def make(root: Path, sleep: float = 0.01) -> Path:
    write_spec(root, {
        "profiles": {"smoke": {"params": {"p": {"files": 4, "sleep": sleep}}}},
        "stages": {
            "one": {"entry": "stages/s.py", "params": "p", "outputs": ["out"]},
            "two": {"entry": "stages/s.py", "params": "p", "inputs": {"x": "one.out"}, "outputs": ["out"], "shards": 2},
            "three": {"entry": "stages/s.py", "params": "p", "inputs": {"x": "one.out"}, "outputs": ["out"]},
            "four": {"entry": "stages/s.py", "params": "p", "inputs": {"x": "three.out"}, "outputs": ["out"]},
        },
    })
    write(root, "stages/s.py", STAGE)
    return root


def outputs(root: Path) -> dict[str, str]:
    """Output digests of every stage of the current plan (as `show --json` reports them)."""
    import json

    code, out, err = cli(root, "show", "*", "--json")
    assert code == 0, err
    res = {}
    st = Store(root)
    for n, info in json.loads(out).items():
        assert info["built"], n
        res[n] = json.dumps(st.manifest(info["key"])["outputs"], sort_keys=True)
    return res


def assert_store_consistent(root: Path) -> None:
    st = Store(root)
    for k in st.keys():
        assert verify_artifact(st, k) == [], k


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, str]:
    root = make(tmp_path_factory.mktemp("ref"))
    rec = run(root, "-j", "2")
    assert rec["_code"] == 0, rec["_err"]
    steps = _steps(root)
    assert {u: sum(1 for ln in steps if ln.split()[0] == u) for u in STEPS} == STEPS and len(steps) == sum(STEPS.values())
    return outputs(root)


HOOK_CASES = [(p, s) for p in KILL_POINTS for s in ("one", "two", "four")]


@pytest.mark.parametrize("point,stage", HOOK_CASES, ids=[f"{p}-{s}" for p, s in HOOK_CASES])
def test_worker_killed_at_point(tmp_path, reference, point, stage):
    root = make(tmp_path)
    if stage != "one":
        assert run(root, "--until", "one")["_code"] == 0
    if stage == "four":
        assert run(root, "--until", "three")["_code"] == 0
    e = {"PALMCAST_TEST_KILL_AT": point}
    p = subprocess.run([sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "-q", stage],
                       env={**env(), **e}, capture_output=True, text=True, timeout=60)
    assert p.returncode == 1, p.stderr
    assert "worker died from signal 9" in p.stderr
    assert_store_consistent(root)
    rec = run(root, "-j", "2")
    assert rec["_code"] == 0, rec["_err"]
    assert not [x for x in (root / "artifacts" / ".tmp").iterdir()]  # leftovers repaired
    assert outputs(root) == reference


SEEDS = list(range(30))
STEPS = {"one": 4, "two#0": 4, "two#1": 4, "two#merge": 1, "three": 4, "four": 4}  # _mark lines per unit
MID_RUN: list[str] = []  # one line per kill proven to land mid-run (printed at the end of the module)


@pytest.fixture(scope="module", autouse=True)
def _report_mid_run_kills(request):
    yield
    if MID_RUN:
        lines = [f"test_engine_crash: {len(MID_RUN)} random kills, each landed mid-run:", *MID_RUN]
        reporter = request.config.pluginmanager.get_plugin("terminalreporter")
        for line in lines:
            print(line)
            if reporter is not None:
                reporter.write_line(line)


def _steps(root: Path) -> list[str]:
    p = root / "marks.log"
    return [ln for ln in p.read_text().splitlines() if not ln.endswith(" end")] if p.exists() else []


@pytest.mark.timeout(180)
@pytest.mark.parametrize("seed", SEEDS)
def test_random_sigkill_of_the_whole_run(tmp_path, reference, seed):
    """The run is SIGKILLed (its whole process group) at a seeded step of its builds: the unit that
    writes that step holds there, so the kill lands while a build is under way, and a seeded pause
    lets the other worker and the runner get anywhere in their own work first (a build, a
    publication, the runner's bookkeeping). Proven after the kill: the runner died of the signal
    (it had not ended), the held build never published."""
    rng = random.Random(seed)
    root = make(tmp_path)
    todo = dict(STEPS)
    if seed % 3 == 1:
        assert run(root, "--until", "one")["_code"] == 0
        del todo["one"]
        (root / "marks.log").unlink()
    records = set((root / "runs").glob("*.json"))
    at = rng.randint(1, sum(todo.values()))
    proc = subprocess.Popen([sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "-q", "-j", "2"],
                            env={**env(), "CRASH_HOLD_AT": str(at)}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    held = root / "marks.log.held"
    try:
        while not held.exists():  # rendezvous: a build is held at step `at`
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.01)
        time.sleep(rng.uniform(0, 0.3))  # where the rest of the run has got to: anywhere
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL  # the runner was still running: the kill landed mid-run
    proc.stderr.close()
    unit, step = held.read_text().split()
    steps = _steps(root)
    assert len(steps) >= at and f"{unit} end" not in (root / "marks.log").read_text()
    assert set((root / "runs").glob("*.json")) == records  # the killed run never recorded an end
    MID_RUN.append(f"  seed {seed}: killed at step {len(steps)} of {sum(todo.values())}, {unit} held at step {step}")
    print(MID_RUN[-1])
    time.sleep(0.05)  # orphans of the group are gone too (same group)
    assert_store_consistent(root)
    (root / "marks.log").unlink()
    held.unlink()
    rec = run(root, "-j", "2")
    assert rec["_code"] == 0, rec["_err"]
    assert unit.split("#")[0] in {n.split("#")[0] for n, s in rec["stages"].items() if s["action"] == "built"}
    assert outputs(root) == reference
    assert_store_consistent(root)


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.slow
@pytest.mark.timeout(60)  # a hang guard (a run that never hears the signal holds forever), not a measurement
@pytest.mark.parametrize("started_ignoring,to", [(False, "group"), (True, "group"), (True, "runner")],
                         ids=["default", "sigint-ignored", "sigint-ignored-runner-only"])
def test_ctrl_c_stops_cleanly(tmp_path, started_ignoring, to):
    """Also when the run starts with SIGINT ignored (inherited from a background shell or a test
    harness): its workers still hear Ctrl-C, and the run must then report interrupted, not ok.
    ``runner-only``: the signal reaches the runner alone (its workers never hear it), so only the
    runner's own handler can stop the run. A build holds (the rendezvous) until the signal: the
    run cannot end before it, however slow the machine."""
    root = make(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "-j", "2"],
                            env={**env(), "CRASH_HOLD_AT": "1"}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_ignore_sigint if started_ignoring else None)
    held = root / "marks.log.held"
    try:
        while not held.exists():
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.01)
        assert any((root / "artifacts" / ".tmp").iterdir())  # a build is in progress
        if to == "runner":
            os.kill(proc.pid, signal.SIGINT)
        else:
            os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate()
    finally:  # a failure (or the timeout) leaves no held worker behind
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, out + err
    assert "interrupted" in err
    assert not list((root / "artifacts" / ".tmp").glob("*"))
    import json

    recs = sorted((root / "runs").glob("*.json"))
    assert json.loads(recs[-1].read_text())["status"] == "interrupted"
