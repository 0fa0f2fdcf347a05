"""The ``device`` parameter type (issue 17): a requested device that is absent stops ``palmcast run``
at plan time with one line naming the parameter, before any stage runs; auto and cpu never look
at the machine; a malformed name is a types error like any other."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from base_project import write_base
from engine_helpers import REPO, cli, counts, write_spec

from palmcast.engine import devices

NO_CUDA = devices.local_cuda()[0] == 0
needs_no_cuda = pytest.mark.skipif(not NO_CUDA, reason="checks a machine where torch sees no CUDA device")


def device_project(root: Path, resources: dict | None = None) -> Path:
    """The engine's base project, unbuilt, with stage ``side`` taking a ``dev: device`` parameter."""
    root.mkdir(exist_ok=True)
    write_base(root)
    spec = yaml.safe_load((root / "pipeline.yaml").read_text())
    spec["profiles"]["smoke"]["params"]["side"]["dev"] = "auto"
    spec["stages"]["side"]["types"] = {"s": "int >= 0", "dev": "device"}
    if resources:
        spec["stages"]["side"]["resources"] = resources
    write_spec(root, spec)
    return root


def refused(root: Path, *args: str) -> str:
    """The one error line of a run that must stop before any work (no stage ran, no run record)."""
    code, out, err = cli(root, "run", "-q", *args)
    assert code == 2, (code, out, err)
    assert counts(root) == {}, "a stage ran before the devices were checked"
    assert not (root / "runs").exists() or not list((root / "runs").glob("*.json"))  # no run started
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


NO_GPU = "requested but torch sees no CUDA device ("


@needs_no_cuda
@pytest.mark.parametrize("value", ["cuda", "cuda:3", "CUDA:0"])
def test_an_absent_gpu_stops_the_plan_with_one_line(tmp_path, value):
    root = device_project(tmp_path / "p")
    line = refused(root, "--set", f"side.dev={value}")
    assert line.startswith(f"palmcast: --set side.dev: {value.lower()} {NO_GPU}") and line.endswith("); use auto or cpu"), line


@needs_no_cuda
def test_a_gpu_set_in_the_profile_names_its_line(tmp_path):
    root = device_project(tmp_path / "p")
    spec = yaml.safe_load((root / "pipeline.yaml").read_text())
    spec["profiles"]["other"]["params"]["side"] = {"dev": "cuda"}
    write_spec(root, spec)
    line = refused(root, "--profile", "other")
    assert line.startswith("palmcast: pipeline.yaml:") and f": profiles.other.params.side.dev: cuda {NO_GPU}" in line
    n = int(line.split(":")[2])
    assert "dev: cuda" in (root / "pipeline.yaml").read_text().splitlines()[n - 1]


@pytest.mark.parametrize("value", ["cpu", "auto", " Auto ", "CPU"])
def test_cpu_and_auto_plan_and_run_without_asking_torch(tmp_path, monkeypatch, value):
    def no_probe():
        raise AssertionError("auto/cpu must not look at the machine")

    monkeypatch.setattr(devices, "local_cuda", no_probe)
    root = device_project(tmp_path / "p")
    code, _, err = cli(root, "run", "-q", "--set", f"side.dev={value}")
    assert code == 0, err
    assert counts(root)["side"] == 1


@pytest.mark.parametrize("value", ["gpu", "cuda:-1", "cuda:x", "tpu", "1"])
def test_a_malformed_device_is_a_types_error(tmp_path, value):
    root = device_project(tmp_path / "p")
    line = refused(root, "--set", f"side.dev={value}")
    assert line.startswith("palmcast: --set side.dev: expected device (auto, cpu, cuda or cuda:N), got "), line


@needs_no_cuda
def test_status_checks_the_name_not_the_machine(tmp_path):
    """status, dag and show build nothing: a GPU study can be inspected from a machine without one."""
    root = device_project(tmp_path / "p")
    assert cli(root, "status", "--set", "side.dev=cuda")[0] == 0
    code, _, err = cli(root, "status", "--set", "side.dev=gpu")
    assert code == 2 and "expected device" in err


def test_a_gpu_machine_gives_the_indices_it_has(tmp_path, monkeypatch):
    monkeypatch.setattr(devices, "local_cuda", lambda: (2, "torch 2.13.0, CUDA 12.8"))
    root = device_project(tmp_path / "p")
    line = refused(root, "--set", "side.dev=cuda:3")
    assert line == ("palmcast: --set side.dev: cuda:3 requested but torch sees 2 CUDA device(s), cuda:0 to cuda:1 "
                    "(torch 2.13.0, CUDA 12.8); use one of them, auto or cpu")
    code, _, err = cli(root, "run", "-q", "--set", "side.dev=cuda:1")  # planned; the stub stage ignores it
    assert code == 0, err


def test_under_ray_a_gpu_needs_the_stage_to_reserve_one(tmp_path, monkeypatch):
    """Refused at plan, before Ray is imported or reached: a Ray task sees only the GPUs it reserves."""
    monkeypatch.setattr(devices, "local_cuda", lambda: (8, "a GPU driver"))  # the driver's GPUs are no matter
    root = device_project(tmp_path / "p")
    line = refused(root, "--executor", "ray", "--set", "side.dev=cuda")
    assert line == ("palmcast: --set side.dev: cuda requested but stage side reserves no GPU (a Ray task sees only "
                    "the GPUs its stage declares); add resources: {gpus: 1} to stage side in pipeline.yaml, or use auto or cpu")
    root = device_project(tmp_path / "q", {"gpus": 1})
    line = refused(root, "--executor", "ray", "--set", "side.dev=cuda:1")
    assert line.endswith("cuda:1 requested but stage side reserves 1 GPU(s) per task, seen as cuda:0 to cuda:0; "
                         "raise its resources: gpus or use cuda")


def test_ray_problem_and_local_problem_rules(monkeypatch):
    assert devices.ray_problem("auto", 0, "s") is None and devices.ray_problem("cpu", 0, "s") is None
    assert devices.ray_problem("cuda", 0.5, "s") is None  # a fraction of a GPU is one visible GPU
    assert devices.ray_problem("cuda:1", 2, "s") is None
    assert "reserves 1 GPU(s)" in devices.ray_problem("cuda:1", 0.5, "s")
    monkeypatch.setattr(devices, "local_cuda", lambda: (1, "t"))
    assert devices.local_problem("cuda:0") is None and devices.local_problem("cuda") is None
    assert "sees 1 CUDA device(s)" in devices.local_problem("cuda:1")


def test_the_torch_build_is_read_without_importing_torch():
    import subprocess
    import sys

    probe = ("import sys\nfrom palmcast.engine import devices\nprint(devices._torch_build())\n"
             "print('TORCH', 'torch' in sys.modules)\n")
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=REPO,
                       env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert "TORCH False" in p.stdout, p.stdout + p.stderr
    import torch

    assert p.stdout.splitlines()[0] == repr((torch.__version__, torch.version.cuda))


@needs_no_cuda
@pytest.mark.parametrize(("override", "message"), [
    ("train.device=cuda", "palmcast: --set train.device: cuda requested but torch sees no CUDA device"),
    ("evaluate.device=cuda:3", "palmcast: --set evaluate.device: cuda:3 requested but torch sees no CUDA device"),
    ("features.device=gpu", "palmcast: --set features.device: expected device (auto, cpu, cuda or cuda:N), got 'gpu' (str)"),
])
def test_the_study_refuses_an_absent_gpu_at_plan(override, message):
    code, _, err = cli(REPO, "run", "--profile", "tiny", "--dry-run", "-q", "--set", override)
    assert code == 2 and err.strip().startswith(message), err
    assert len(err.strip().splitlines()) == 1
