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


def test_idle_workers_exit_when_the_run_ends(tmp_path):
    make(tmp_path)
    views = shard_views(tmp_path)
    deadline = time.time() + 10
    while time.time() < deadline:
        try:
            os.kill(views[0]["pid"], 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail("the pool worker outlived the run")
