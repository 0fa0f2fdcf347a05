"""Issue 35: a profile marked ``sized_for_gpu`` planned on a machine where torch sees no CUDA device
gets one note line (and nothing else changes); with a GPU, or without the mark, there is none."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml
from engine_helpers import cli, write_spec


@pytest.fixture
def gpu_proj(proj: Path) -> Path:
    for d in ("artifacts", "runs", ".palmcast"):
        shutil.rmtree(proj / d, ignore_errors=True)
    spec = yaml.safe_load((proj / "pipeline.yaml").read_text())
    spec["profiles"]["smoke"]["params"]["side"] = {"s": 1, "device": "auto"}
    spec["profiles"]["big"] = {"extends": "other", "sized_for_gpu": True}
    spec["profiles"]["other"]["sized_for_gpu"] = False
    write_spec(proj, spec)
    return proj


@pytest.mark.parametrize(("profile", "gpus", "noted"), [("big", 0, True), ("big", 1, False), ("other", 0, False),
                                                         ("smoke", 0, False)])
def test_a_gpu_sized_profile_on_a_cpu_only_machine_is_noted_once(gpu_proj, monkeypatch, profile, gpus, noted):
    from palmcast.engine import devices

    monkeypatch.setattr(devices, "local_cuda", lambda: (gpus, "torch 2.13.0+cpu is built without CUDA"))
    code, out, err = cli(gpu_proj, "run", "--dry-run", "--profile", profile)
    assert code == 0, err
    note = [ln for ln in err.splitlines() if "sized for a GPU" in ln]
    assert len(note) == noted
    if noted:
        assert note[0] == ("palmcast: note: profile 'big' is sized for a GPU (sized_for_gpu in pipeline.yaml) but torch "
                           "sees no CUDA device here (torch 2.13.0+cpu is built without CUDA): its device: auto stages "
                           "run on the CPU, many times slower (docs/model.md, \"Devices\")")


def test_sized_for_gpu_must_be_a_bool(gpu_proj):
    spec = yaml.safe_load((gpu_proj / "pipeline.yaml").read_text())
    spec["profiles"]["big"]["sized_for_gpu"] = "very"
    write_spec(gpu_proj, spec)
    code, _, err = cli(gpu_proj, "status", "--profile", "big")
    assert code == 2 and "profiles.big.sized_for_gpu" in err and len(err.strip().splitlines()) == 1
