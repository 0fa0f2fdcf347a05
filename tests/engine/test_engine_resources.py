"""`resources:` in pipeline.yaml: defaults, validation, and the planning-time placement check."""

from __future__ import annotations

import json
import sys

import pytest
from engine_helpers import cli, write, write_spec

from palmcast.engine.resolve import resolve
from palmcast.engine.resources import GIB, Resources, unplaceable
from palmcast.engine.spec import load_spec

STAGE = "def run(ctx):\n    ctx.outputs['out'].write_text('x')\n"


def project(root, resources=None):
    root.mkdir(parents=True, exist_ok=True)
    stage = {"entry": "stages/s.py", "outputs": ["out"]}
    if resources is not None:
        stage["resources"] = resources
    write_spec(root, {"profiles": {"smoke": {}}, "stages": {"a": stage, "b": {"entry": "stages/s.py", "outputs": ["out"]}}})
    write(root, "stages/s.py", STAGE)
    return root


def test_defaults_and_declared(tmp_path):
    project(tmp_path, {"cpus": 2, "gpus": 0.5, "memory_gb": 8})
    plan = resolve(load_spec(tmp_path / "pipeline.yaml", None), None)
    assert plan.instances["a"].resources == Resources(cpus=2, gpus=0.5, memory_gb=8)
    assert plan.instances["b"].resources == Resources(cpus=1, gpus=0, memory_gb=0)
    assert Resources(2, 1, 8).ray_options() == {"num_cpus": 2, "num_gpus": 1, "memory": 8 * GIB}
    assert Resources().ray_options() == {"num_cpus": 1, "num_gpus": 0}  # no memory reservation by default


def test_resources_do_not_change_keys(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    project(a)
    project(b, {"cpus": 4, "gpus": 1})
    keys = []
    for root in (a, b):
        code, out, err = cli(root, "show", "a", "--json")
        assert code == 0, err
        keys.append(json.loads(out)["a"]["key"])
    assert keys[0] == keys[1]


@pytest.mark.parametrize("resources,expect", [
    ({"gpu": 1}, ["stages.a.resources.gpu", "unknown key 'gpu'", "did you mean 'gpus'"]),
    ({"cpus": -1}, ["stages.a.resources.cpus", "greater than or equal to 0"]),
    ({"memory_gb": "8G"}, ["stages.a.resources.memory_gb", "valid number"]),
])
def test_bad_resources_are_one_line(tmp_path, resources, expect):
    code, out, err = cli(project(tmp_path, resources), "run")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    for e in expect:
        assert e in lines[0], err


def test_unplaceable_names_the_stage():
    cpu_nodes = [{"CPU": 4.0, "memory": 16 * GIB}, {"CPU": 2.0, "memory": 8 * GIB}]
    assert unplaceable({"a": Resources(4), "b": Resources(1, 0, 8)}, cpu_nodes, "here") is None
    msg = unplaceable({"a": Resources(), "train[goal]": Resources(gpus=1)}, cpu_nodes, "at h:1")
    assert msg is not None and "stage train[goal] needs 1 CPU, 1 GPU" in msg and "has no GPU" in msg
    msg = unplaceable({"big": Resources(cpus=8)}, cpu_nodes, "at h:1")
    assert msg is not None and "stage big needs 8 CPU" in msg and "largest node has 4 CPU, 0 GPU, 16 GiB" in msg
    gpu_nodes = [*cpu_nodes, {"CPU": 8.0, "GPU": 1.0, "memory": 32 * GIB}]
    assert unplaceable({"train[goal]": Resources(gpus=1)}, gpu_nodes, "") is None
    assert unplaceable({"train[goal]": Resources(gpus=2)}, gpu_nodes, "") is not None


@pytest.mark.parametrize("args,expect", [
    (["--address", "h:1"], "--address applies to --executor ray only"),
    (["--retries", "1"], "--retries applies to --executor ray only"),
    (["--executor", "ray", "--retries", "-1"], "--retries must be >= 0"),
    (["--executor", "dask"], "invalid choice: 'dask'"),
])
def test_bad_executor_arguments(tmp_path, args, expect):
    code, out, err = cli(project(tmp_path), "run", *args)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and expect in lines[0], err


def test_ray_missing_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    code, out, err = cli(project(tmp_path), "run", "--executor", "ray")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "pip install 'palmcast[ray]'" in lines[0], err
    assert not (tmp_path / "artifacts").exists() or not list((tmp_path / "artifacts").glob("??"))
