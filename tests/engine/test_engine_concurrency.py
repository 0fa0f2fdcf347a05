"""Simultaneous `palmcast run` processes: no errors, every stage executed exactly once."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from engine_helpers import counts, env, write, write_spec

STAGE = """
import os, time

def run(ctx):
    with open(os.path.join(os.environ["PALMCAST_ROOT"], "counts.log"), "a") as f:
        f.write(ctx.name + "\\n")
    time.sleep(ctx.params["sleep"])
    src = ctx.inputs["x"].read_text() if "x" in ctx.inputs else ""
    ctx.outputs["out"].write_text(src + ctx.name + ";")
"""


def make(root):
    write_spec(root, {
        "profiles": {"smoke": {"params": {"p": {"sleep": 0.05}}}},
        "stages": {
            "a": {"entry": "stages/s.py", "params": "p", "outputs": ["out"]},
            "b": {"entry": "stages/s.py", "params": "p", "inputs": {"x": "a.out"}, "outputs": ["out"]},
            "c": {"entry": "stages/s.py", "params": "p", "inputs": {"x": "a.out"}, "outputs": ["out"], "foreach": ["u", "v"]},
            "d": {"entry": "stages/s.py", "params": "p", "inputs": {"x": "c[u].out"}, "outputs": ["out"]},
        },
    })
    write(root, "stages/s.py", STAGE)
    return root


@pytest.mark.parametrize("n", [2, pytest.param(8, marks=pytest.mark.slow)])
def test_simultaneous_runs_build_each_stage_once(tmp_path, n):
    root = make(tmp_path)
    procs = [subprocess.Popen([sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "--json", "-q", "-j", "2"],
                              env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(n)]
    results = [p.communicate(timeout=120) for p in procs]
    for p, (out, err) in zip(procs, results, strict=True):
        assert p.returncode == 0, err
        assert json.loads(out)["status"] == "ok"
    assert counts(root) == {"a": 1, "b": 1, "c[u]": 1, "c[v]": 1, "d": 1}
    assert (root / "artifacts/latest/smoke/d/out").read_text() == "a;c[u];d;"
    built = [json.loads(out)["stages"] for out, _ in results]
    for stage in ("a", "b", "c[u]", "c[v]", "d"):
        assert sum(s[stage]["action"] == "built" for s in built) == 1, stage
