"""evaluate and localisation give the same bytes whatever thread count their worker starts with
(issue 21): a local worker starts torch and OpenBLAS on every core, a Ray task on the CPUs it
reserves (OMP_NUM_THREADS); the stages pin their own (``threads``, default 1)."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
from test_stages import FEAT_PARAMS, _ctx, make_study

from palmcast.runtime.threads import pin_threads, set_blas_threads
from stages import features as features_stage
from stages import train as train_stage

REPO = Path(__file__).resolve().parents[2]

# Runs one stage in a fresh process: argv = stage, params (JSON), inputs (JSON), output name, output dir.
RUN_STAGE = """
import importlib, json, sys
from pathlib import Path
from palmcast.engine import StageContext
stage, params, inputs, output, out = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3]), sys.argv[4], Path(sys.argv[5])
(out / "work").mkdir(parents=True)
ctx = StageContext(name=stage, params=params, inputs={k: Path(v) for k, v in inputs.items()},
                   outputs={output: out / output}, workdir=out / "work", variant="uncond", show_progress=False)
importlib.import_module(f"stages.{stage}").run(ctx)
import torch
print("THREADS", torch.get_num_threads())
"""


def digests(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


def run_with_threads(threads: int, stage: str, params: dict, inputs: dict, output: str, out: Path) -> dict[str, str]:
    """The stage in a process started as a worker with ``threads`` cores starts (torch, OpenMP, OpenBLAS)."""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    env.update(PYTHONPATH=str(REPO), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
               OMP_NUM_THREADS=str(threads), OPENBLAS_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    p = subprocess.run([sys.executable, "-c", RUN_STAGE, stage, json.dumps(params),
                        json.dumps({k: str(v) for k, v in inputs.items()}), output, str(out)],
                       capture_output=True, text=True, env=env, cwd=REPO, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "THREADS 1" in p.stdout  # the stage pinned its own (threads: 1, the default)
    return digests(out / output)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("threads")
    # 160 clips: from about 100 rows on, OpenBLAS splits the gate's products over threads, so an
    # unpinned stage gives other bytes at 2 threads than at 1 (checked)
    clips, labels = make_study(tmp / "study", 160, 60)
    # 4 x 7 tokens (the smoke profile's grid): enough rows for torch's products to split over threads
    feat = {**FEAT_PARAMS, "input_size": [128, 224]}
    features_stage.run(_ctx(tmp, "features", feat, {"clips": clips, "labels": labels}, "features"))
    params = {"goal": False, "fraction": 1.0,
              "model": {"d_model": 64, "n_heads": 4, "n_enc_layers": 2, "n_dec_layers": 2, "latent_dim": 8,
                        "cvae_hidden": 64},
              "train": {"epochs": 1, "batch_size": 16}}
    ins = {"features": tmp / "features", "labels": labels}
    train_stage.run(_ctx(tmp, "model", params, ins, "model", variant="uncond"))
    return tmp, clips, labels


def test_evaluate_is_byte_identical_at_1_and_2_threads(tmp_path, trained):
    tmp, clips, labels = trained
    inputs = {"model": tmp / "model", "features": tmp / "features", "labels": labels, "clips": clips}
    params = {"num_samples": 20, "seed": 0, "figures": 1}
    one = run_with_threads(1, "evaluate", params, inputs, "metrics", tmp_path / "t1")
    two = run_with_threads(2, "evaluate", params, inputs, "metrics", tmp_path / "t2")
    assert "metrics.json" in one and any(k.startswith("trajectories/") for k in one)
    assert one == two


def test_localisation_is_byte_identical_at_1_and_2_threads(tmp_path, trained):
    from palmcast.trials.views import ViewsConfig, render_views

    tmp, _, labels = trained
    render_views(ViewsConfig(views_per_cell=1, scene={"width": 64, "height": 48}), tmp_path / "views")
    inputs = {"features": tmp / "features", "labels": labels, "robot_views": tmp_path / "views"}
    params = {"row": 3}
    one = run_with_threads(1, "localisation", params, inputs, "gate", tmp_path / "t1")
    two = run_with_threads(2, "localisation", params, inputs, "gate", tmp_path / "t2")
    assert set(one) == {"gate.json", "gate.md"} and one == two


def test_pin_threads_sets_torch_opencv_and_openblas():
    import ctypes

    import torch

    from palmcast.runtime.threads import _mapped_openblas

    before = (torch.get_num_threads(), cv2.getNumThreads())
    try:
        pin_threads(1)
        assert (torch.get_num_threads(), cv2.getNumThreads()) == (1, 1)
        assert set_blas_threads(1) >= 1  # numpy's OpenBLAS at least
        for path in _mapped_openblas():
            lib = ctypes.CDLL(path)
            get = next((getattr(lib, n) for n in ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
                                                  "openblas_get_num_threads") if hasattr(lib, n)), None)
            if get is not None:
                assert get() == 1, path
        with pytest.raises(ValueError, match="threads=0: must be an int >= 1"):
            pin_threads(0)
    finally:
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])
