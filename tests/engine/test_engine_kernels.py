"""The kernel cap: which variables `palmcast run` sets, where, and that a user's own setting wins."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from engine_helpers import REPO, env, write, write_spec

from palmcast.engine.kernels import X86_64_V3, apply, settings
from palmcast.engine.platform_info import cpuinfo

STAGE = """
import json, os

def run(ctx):
    d = ctx.outputs["out"]
    d.mkdir()
    (d / "env.json").write_text(json.dumps({k: os.environ.get(k) for k in ctx.params["keys"]}))
"""
AVX2 = {"avx2", "fma"} <= set(cpuinfo()[1]) and os.uname().machine == "x86_64"


def test_the_cap_applies_to_x86_cpus_with_avx2_and_fma_only():
    assert settings("x86-64-v3", "x86_64", ["sse4_2", "avx", "avx2", "fma"]) == X86_64_V3
    assert settings("x86-64-v3", "x86_64", ["sse4_2", "avx", "avx2", "fma", "avx512f"]) == X86_64_V3
    assert settings("x86-64-v3", "x86_64", ["sse4_2", "avx"]) == {}  # below the cap: its own kernels
    assert settings("x86-64-v3", "aarch64", ["neon", "asimd"]) == {}
    assert settings("native", "x86_64", ["avx2", "fma"]) == {}


def test_apply_keeps_what_the_environment_already_says():
    environ = {"OPENBLAS_CORETYPE": "Sandybridge"}
    chosen = apply("x86-64-v3", environ)
    assert environ["OPENBLAS_CORETYPE"] == "Sandybridge" and "OPENBLAS_CORETYPE" not in chosen
    if AVX2:
        assert chosen == {k: v for k, v in X86_64_V3.items() if k != "OPENBLAS_CORETYPE"}
    assert apply("native", {}) == {}


def _project(root: Path) -> Path:
    write_spec(root, {"default_profile": "smoke", "profiles": {"smoke": {"params": {"p": {"keys": sorted(X86_64_V3)}}}},
                      "stages": {"probe": {"entry": "stages/probe.py", "params": "p", "outputs": ["out"]}}})
    write(root, "stages/probe.py", STAGE)
    return root


def _seen(root: Path, *args: str, **extra: str) -> tuple[dict, dict]:
    """What the stage saw of the cap's variables, and what its manifest recorded; the caller's own set aside."""
    e = {k: v for k, v in env().items() if k not in X86_64_V3}
    e.update(extra)
    e["PYTHONPATH"] = str(REPO)
    p = subprocess.run([sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "-q", "--json", *args],
                       capture_output=True, text=True, env=e)
    assert p.returncode == 0, p.stderr
    record = json.loads(p.stdout)
    key = record["stages"]["probe"]["key"]
    manifest = json.loads((root / "artifacts" / key[:2] / key / "manifest.json").read_text())
    return json.loads((root / "artifacts" / key[:2] / key / "out" / "env.json").read_text()), manifest["platform"]["env"]


@pytest.mark.skipif(not AVX2, reason="the cap applies to x86-64 CPUs with AVX2 and FMA")
def test_a_build_runs_under_the_cap_and_its_manifest_says_so(tmp_path):
    root = _project(tmp_path)
    seen, recorded = _seen(root, OPENBLAS_CORETYPE="Sandybridge")
    assert seen == {**X86_64_V3, "OPENBLAS_CORETYPE": "Sandybridge"}  # the user's own value wins
    assert {k: recorded[k] for k in X86_64_V3} == seen


def test_native_kernels_set_nothing(tmp_path):
    root = _project(tmp_path)
    seen, recorded = _seen(root, "--kernels", "native")
    assert seen == dict.fromkeys(X86_64_V3)
    assert not set(recorded) & set(X86_64_V3)


@pytest.mark.skipif(not AVX2, reason="the cap applies to x86-64 CPUs with AVX2 and FMA")
def test_verify_recompute_rebuilds_under_the_same_cap(tmp_path):
    root = _project(tmp_path)
    _seen(root)
    e = {k: v for k, v in env().items() if k not in X86_64_V3}
    e["PYTHONPATH"] = str(REPO)
    verify = [sys.executable, "-m", "palmcast.engine", "-C", str(root), "verify", "--recompute", "probe"]
    p = subprocess.run(verify, capture_output=True, text=True, env=e)
    assert p.returncode == 0 and "deterministic  probe" in p.stdout, p.stdout + p.stderr
    p = subprocess.run([*verify, "--kernels", "native"], capture_output=True, text=True, env=e)
    assert p.returncode != 0 and "NOT DETERMINISTIC  probe" in p.stderr, p.stdout + p.stderr


LIBRARIES = """
import ctypes, glob, json, os

import cv2
import numpy
import torch
from numpy._core._multiarray_umath import __cpu_features__


def _openblas_core():
    # numpy's own OpenBLAS (DYNAMIC_ARCH) says which core's kernels it loaded
    lib = ctypes.CDLL(glob.glob(os.path.join(os.path.dirname(numpy.__file__), os.pardir, "numpy.libs", "libscipy_openblas*.so"))[0])
    f = next(getattr(lib, n) for n in ("scipy_openblas_get_corename64_", "openblas_get_corename64_", "openblas_get_corename")
             if hasattr(lib, n))
    f.restype = ctypes.c_char_p
    return f().decode()


def run(ctx):
    d = ctx.outputs["out"]
    d.mkdir()
    (d / "libs.json").write_text(json.dumps({
        "torch": torch.backends.cpu.get_cpu_capability(),
        "openblas": _openblas_core(),
        "numpy": {k: bool(__cpu_features__.get(k)) for k in ("AVX2", "FMA3", "AVX512F", "AVX512_SKX", "AVX512_ICL")},
        # OpenCV marks a dispatch target it will not use with "?": "*AVX512-SKX?"
        "opencv": [f.lstrip("*") for f in cv2.getCPUFeaturesLine().split() if not f.endswith("?")],
    }))
"""
AVX512 = AVX2 and "avx512f" in cpuinfo()[1]


def _libraries(root: Path, *args: str) -> dict:
    """What torch, numpy, numpy's OpenBLAS and OpenCV say of their own kernels inside a build (a fresh
    worker process: the variables act only when a library loads)."""
    root.mkdir()
    write_spec(root, {"default_profile": "smoke", "profiles": {"smoke": {"params": {}}},
                      "stages": {"libs": {"entry": "stages/libs.py", "outputs": ["out"]}}})
    write(root, "stages/libs.py", LIBRARIES)
    e = {k: v for k, v in env().items() if k not in X86_64_V3}
    e["PYTHONPATH"] = str(REPO)
    p = subprocess.run([sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "-q", "--json", *args],
                       capture_output=True, text=True, env=e)
    assert p.returncode == 0, p.stderr
    key = json.loads(p.stdout)["stages"]["libs"]["key"]
    return json.loads((root / "artifacts" / key[:2] / key / "out" / "libs.json").read_text())


@pytest.mark.slow
@pytest.mark.skipif(not AVX2, reason="the cap applies to x86-64 CPUs with AVX2 and FMA")
def test_the_libraries_themselves_run_avx2_kernels_under_the_cap(tmp_path):
    capped = _libraries(tmp_path / "capped")
    native = _libraries(tmp_path / "native", "--kernels", "native")
    assert capped["torch"] == "AVX2", capped
    assert capped["openblas"] == "Haswell", capped
    assert capped["numpy"]["AVX2"] and capped["numpy"]["FMA3"], capped
    assert not capped["numpy"]["AVX512_SKX"] and not capped["numpy"]["AVX512_ICL"], capped
    assert "AVX2" in capped["opencv"] and not any(f.startswith("AVX512") for f in capped["opencv"]), capped
    if AVX512:  # here the cap is what makes the difference: natively each library takes AVX-512
        assert native["torch"] == "AVX512", native
        assert native["openblas"] != "Haswell", native
        assert native["numpy"]["AVX512_SKX"], native
        assert "AVX512-SKX" in native["opencv"], native


def test_the_command_line_offers_exactly_the_modes():
    from palmcast.engine.cli import build_parser
    from palmcast.engine.kernels import DEFAULT, MODES

    for command in ("run", "verify"):
        sub = build_parser(command)._subparsers._group_actions[0].choices[command]  # noqa: SLF001
        action = next(a for a in sub._actions if a.dest == "kernels")  # noqa: SLF001
        assert tuple(action.choices) == MODES and action.default == DEFAULT
