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
import time

def run(ctx):
    d = ctx.outputs["out"]
    d.mkdir()
    src = ",".join(sorted(f.name for f in ctx.inputs["x"].iterdir())) if "x" in ctx.inputs else "seed"
    for i in range(ctx.params["files"]):
        (d / f"{i}.txt").write_text(f"{src}|{ctx.name}|{i}|" + "z" * 2000)
        time.sleep(ctx.params["sleep"])
    if ctx.shard is not None:
        (d / "shard.txt").write_text(str(ctx.shard.index))

def merge(ctx):
    d = ctx.outputs["out"]
    d.mkdir()
    for s in ctx.shard_outputs:
        for f in sorted(s["out"].iterdir()):
            (d / f"{s['out'].parent.name[:6]}-{f.name}").write_bytes(f.read_bytes())
    (d / "n.txt").write_text(str(len(ctx.shard_outputs)))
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


@pytest.mark.parametrize("seed", SEEDS)
def test_random_sigkill_of_the_whole_run(tmp_path, reference, seed):
    rng = random.Random(seed)
    root = make(tmp_path)
    if seed % 3 == 1:
        assert run(root, "--until", "one")["_code"] == 0
    proc = subprocess.Popen([sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "-q", "-j", "2"],
                            env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    time.sleep(rng.uniform(0.05, 1.2))
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()
    time.sleep(0.05)  # orphans of the group are gone too (same group)
    assert_store_consistent(root)
    rec = run(root, "-j", "2")
    assert rec["_code"] == 0, rec["_err"]
    assert outputs(root) == reference
    assert_store_consistent(root)


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.slow
@pytest.mark.parametrize("started_ignoring", [False, True], ids=["default", "sigint-ignored"])
def test_ctrl_c_stops_cleanly(tmp_path, started_ignoring):
    """Also when the run starts with SIGINT ignored (inherited from a background shell or a test
    harness): its workers still hear Ctrl-C, and the run must then report interrupted, not ok."""
    # 4 s per stage: a loaded CI machine still sends the signal while a build is running
    root = make(tmp_path, sleep=1.0)
    proc = subprocess.Popen([sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "-j", "2"],
                            env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_ignore_sigint if started_ignoring else None)
    building = root / "artifacts" / ".tmp"
    deadline = time.time() + 60
    while time.time() < deadline and not (building.is_dir() and any(building.iterdir())):
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before any build showed up in artifacts/.tmp"
    time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, out + err
    assert "interrupted" in err
    assert not list((root / "artifacts" / ".tmp").glob("*"))
    import json

    recs = sorted((root / "runs").glob("*.json"))
    assert json.loads(recs[-1].read_text())["status"] == "interrupted"
