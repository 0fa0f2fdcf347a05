"""Worker reuse (palmcast/engine/pool.py).

A local worker builds unit after unit while it stays clean; every unit must still see
the state a fresh fork of the runner would see, and a unit that imports a module, fails
or leaves something running gets a fresh process next time.
"""

from __future__ import annotations

import json
import os
import time

import pytest
from engine_helpers import run, write, write_spec

from palmcast.engine.store import Store

# Each shard records its pid and the process state it found, then changes that state.
PROBE = """
import logging, os, signal, socket, sys, warnings

def run(ctx):
    seen = {
        "pid": os.getpid(),
        "leak": os.environ.get("PALMCAST_TEST_LEAK"),
        "cwd": os.getcwd(),
        "umask": os.umask(0o077),
        "path": "/nonexistent-palmcast" in sys.path,
        "handlers": len(logging.getLogger().handlers),
        "usr1": signal.getsignal(signal.SIGUSR1) is signal.SIG_DFL,
        "filters": len(warnings.filters),
        "timeout": socket.getdefaulttimeout(),
        "module": "stages.s" in sys.modules and getattr(sys.modules["stages.s"], "MARK", None),
    }
    os.environ["PALMCAST_TEST_LEAK"] = "1"
    os.chdir("/")
    sys.path.append("/nonexistent-palmcast")
    logging.getLogger().addHandler(logging.NullHandler())
    signal.signal(signal.SIGUSR1, lambda *a: None)
    warnings.simplefilter("error")
    socket.setdefaulttimeout(3.0)
    globals()["MARK"] = "stale"
    IMPORT
    ctx.outputs["out"].write_text(json.dumps(seen))

def merge(ctx):
    ctx.outputs["out"].write_text(json.dumps([json.loads(s["out"].read_text()) for s in ctx.shard_outputs]))
"""


def make(root, body: str = "pass", shards: int = 4) -> None:
    write_spec(root, {"profiles": {"smoke": {"params": {}}},
                      "stages": {"a": {"entry": "stages/s.py", "outputs": ["out"], "shards": shards}}})
    write(root, "stages/s.py", "import json\n" + PROBE.replace("IMPORT", body))
    write(root, "stages/helper.py", "X = 1\n")


def shard_views(root) -> list[dict]:
    rec = run(root, "-j", "1")
    assert rec["_code"] == 0, rec["_err"]
    st = Store(root)
    return json.loads((st.path(rec["stages"]["a"]["key"]) / "out").read_text())


def test_a_worker_serves_unit_after_unit_and_each_sees_a_fresh_state(tmp_path):
    make(tmp_path)
    views = shard_views(tmp_path)
    assert len({v["pid"] for v in views}) == 1  # one process built the four shards
    fresh = {"leak": None, "cwd": str(tmp_path), "umask": views[0]["umask"], "path": False,
             "handlers": views[0]["handlers"], "usr1": True, "filters": views[0]["filters"], "timeout": None,
             "module": None}
    for v in views:
        assert {k: v[k] for k in fresh} == fresh


def test_a_unit_that_imports_a_module_gets_a_fresh_worker_next(tmp_path):
    make(tmp_path, body="import stages.helper")
    assert len({v["pid"] for v in shard_views(tmp_path)}) == 4


def test_a_unit_that_leaves_a_thread_gets_a_fresh_worker_next(tmp_path):
    make(tmp_path, body="import threading, time; threading.Thread(target=time.sleep, args=(2,), daemon=True).start()")
    assert len({v["pid"] for v in shard_views(tmp_path)}) == 4


def test_reuse_can_be_turned_off(tmp_path, monkeypatch):
    monkeypatch.setenv("PALMCAST_WORKER_REUSE", "0")
    make(tmp_path)
    assert len({v["pid"] for v in shard_views(tmp_path)}) == 4


def test_a_worker_that_exits_mid_unit_fails_only_that_unit(tmp_path):
    make(tmp_path, body="os._exit(7) if ctx.shard.index == 1 else None")
    rec = run(tmp_path, "-j", "1", "-k")
    assert rec["_code"] == 1
    units = rec["stages"]["a"]["units"]
    assert units["a#shard-1-of-4"]["error"] == "worker exited with status 7"
    assert [units[f"a#shard-{i}-of-4"]["status"] for i in (0, 2, 3)] == ["built"] * 3
    assert not list((tmp_path / "artifacts" / ".tmp").iterdir())


@pytest.mark.timeout(60)  # a hang guard: a worker that never exits fails here
def test_idle_workers_exit_when_the_run_ends(tmp_path):
    make(tmp_path)
    views = shard_views(tmp_path)
    while True:
        try:
            os.kill(views[0]["pid"], 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)


# At -j 1 the runner queues the next ready unit behind the busy worker (local_executor.queue).
TIMED = """
import json, os

def run(ctx):
    if ctx.shard.index == FAIL:
        raise RuntimeError("shard failed on purpose")
    for _ in range(6 if ctx.shard.index == 0 else 1):  # the work, counted in lines of ticks.log
        with open(os.path.join(os.environ["PALMCAST_ROOT"], "ticks.log"), "a") as f:
            f.write("tick\\n")
    ctx.outputs["out"].write_text(json.dumps({"pid": os.getpid(), "start": START}))

def merge(ctx):
    ctx.outputs["out"].write_text("[]")
"""


def make_timed(root, fail: int = -1) -> None:
    write_spec(root, {"profiles": {"smoke": {"params": {}}},
                      "stages": {"a": {"entry": "stages/s.py", "outputs": ["out"], "shards": 4}}})
    write(root, "stages/s.py", TIMED.replace("FAIL", str(fail)).replace("START", "0"))


def test_a_queued_unit_is_timed_and_announced_from_its_own_start(tmp_path, monkeypatch):
    import types

    from engine_helpers import cli

    from palmcast.engine import schedule

    make_timed(tmp_path)
    code, out, err = cli(tmp_path, "run", "-j", "1")
    assert code == 0, err
    lines = [ln.split()[1:3] for ln in out.splitlines()
             if ln.split()[1:2] in (["running"], ["built"]) and ln.split()[2].startswith("a#")]
    units = [f"a#shard-{i}-of-4" for i in range(4)] + ["a#merge"]
    assert lines == [[w, u] for u in units for w in ("running", "built")]  # one at a time, in order
    # the runner's clock, for this run, counts the ticks the stages wrote (no wall time): shard 0
    # writes 6, each other shard 1; shard 1 waits queued in the worker's pipe while shard 0 works
    ticks = tmp_path / "ticks.log"
    ticks.unlink()
    monkeypatch.setattr(schedule, "time", types.SimpleNamespace(
        monotonic=lambda: float(len(ticks.read_text().split()) if ticks.exists() else 0)))
    rec = run(tmp_path, "-j", "1", "--force", "a")
    durations = {u: rec["stages"]["a"]["units"][u]["duration_s"] for u in units}
    assert durations["a#shard-0-of-4"] >= 6
    assert durations["a#shard-1-of-4"] <= 1  # queued behind shard 0: not charged its 6 ticks


def test_a_unit_queued_behind_a_failure_never_starts(tmp_path):
    make_timed(tmp_path, fail=1)
    rec = run(tmp_path, "-j", "1")
    assert rec["_code"] == 1
    units = rec["stages"]["a"]["units"]
    assert units["a#shard-1-of-4"]["status"] == "failed"
    for i in (2, 3):  # shard 2 was queued behind shard 1; without -k neither it nor 3 may run
        assert units[f"a#shard-{i}-of-4"]["status"] == "skipped"
        assert not Store(tmp_path).complete(units[f"a#shard-{i}-of-4"]["key"])
    rec = run(tmp_path, "-j", "1", "-k")  # with -k the one queued behind the failure runs after all
    assert [rec["stages"]["a"]["units"][f"a#shard-{i}-of-4"]["status"] for i in (2, 3)] == ["built", "built"]


@pytest.mark.parametrize(("jobs", "reuse", "queued"), [("1", "1", 3), ("2", "1", 0), ("1", "0", 0)])
def test_only_a_lone_reusable_worker_gets_a_job_queued(tmp_path, monkeypatch, jobs, reuse, queued):
    from palmcast.engine import local_executor

    taken = []
    real = local_executor.LocalExecutor.queue

    def counting(self, uid, *a):
        ok = real(self, uid, *a)
        taken.extend([uid] if ok else [])
        return ok

    monkeypatch.setattr(local_executor.LocalExecutor, "queue", counting)
    monkeypatch.setenv("PALMCAST_WORKER_REUSE", reuse)
    make_timed(tmp_path)
    assert run(tmp_path, "-j", jobs)["_code"] == 0
    assert len(taken) == queued  # shards 1-3 behind their predecessors; the merge waits for all four


QUEUE_SEEN = """
import os, signal, time

def run(ctx):
    if ctx.shard.index == 0:
        marks, runner = os.environ["PALMCAST_ROOT"], os.getppid()
        while not os.path.exists(os.path.join(marks, "queued")):  # written by the runner's queue (the test's wrapper)
            if os.getppid() != runner:
                os._exit(1)  # no orphan spins on
            time.sleep(0.01)
        if os.path.exists(os.path.join(marks, "to-group")):
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C reaches the worker too
        os.kill(os.getppid(), signal.SIGINT)  # and the runner (this test's process)
        while os.getppid() == runner:
            time.sleep(0.05)
        os._exit(1)
    ctx.outputs["out"].write_text("x")

def merge(ctx):
    ctx.outputs["out"].write_text("m")
"""


@pytest.mark.timeout(60)  # a hang guard: a job never queued (or a signal never heard) holds shard 0 forever
@pytest.mark.parametrize("to_group", [True, False], ids=["ctrl-c", "sigint-to-the-runner-only"])
def test_ctrl_c_at_j1_never_starts_the_queued_unit(tmp_path, monkeypatch, to_group):
    """The run is in this process; shard 0 signals it once the runner has queued shard 1 behind it
    (the rendezvous: the queue writes ``queued``), so shard 1 is in the worker's pipe when Ctrl-C comes."""
    from engine_helpers import cli

    from palmcast.engine import local_executor

    real = local_executor.LocalExecutor.queue
    queued = []

    def marking(self, uid, *a):
        ok = real(self, uid, *a)
        if ok:
            queued.append(uid)
            (tmp_path / "queued").write_text(uid)
        return ok

    monkeypatch.setattr(local_executor.LocalExecutor, "queue", marking)
    write_spec(tmp_path, {"profiles": {"smoke": {"params": {}}},
                          "stages": {"a": {"entry": "stages/s.py", "outputs": ["out"], "shards": 3}}})
    write(tmp_path, "stages/s.py", QUEUE_SEEN)
    if to_group:
        (tmp_path / "to-group").write_text("")
    code, out, err = cli(tmp_path, "run", "-q", "-j", "1")
    assert code == 130, out + err
    assert queued[:1] == ["a#shard-1-of-3"], queued
    building = tmp_path / "artifacts" / ".tmp"
    assert not list(building.glob("*"))
    published = [p for p in (tmp_path / "artifacts").glob("??/*") if (p / "manifest.json").is_file()]
    assert published == []  # neither the interrupted shard nor the one queued behind it
