"""The machine a run ran on, for manifests and run records (never in keys).

Results can differ between CPUs with the same keys (docs/findings/2026-12-17-cpu-spread.md):
a record says which CPU model and SIMD extensions, which OS and kernel, which thread
and SIMD-dispatch settings, so two runs can be told apart. Read from ``/proc`` and
``/etc/os-release`` without importing ``platform`` or ``importlib.metadata`` (a no-op run
stays cheap); package versions come from the stages' key components.
"""

from __future__ import annotations

import os
import sys
from functools import lru_cache
from typing import Any

# SIMD extensions that change which kernels numpy, torch (ATen), BLAS and MuJoCo dispatch to
ISA_FLAGS = ("sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512bw", "avx512vl", "avx512dq",
             "avx512_vnni", "avx512_bf16", "avx_vnni", "amx_tile", "amx_bf16", "neon", "asimd", "sve")
# environment settings that change results or their speed
ENV_KEYS = ("ATEN_CPU_CAPABILITY", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
            "OPENBLAS_CORETYPE", "MKL_ENABLE_INSTRUCTIONS", "MKL_CBWR", "NPY_DISABLE_CPU_FEATURES",
            "ONEDNN_MAX_CPU_ISA", "OPENCV_CPU_DISABLE", "LP_NATIVE_VECTOR_WIDTH", "MUJOCO_GL",
            "PYOPENGL_PLATFORM", "CUDA_VISIBLE_DEVICES")
VERSIONED = ("numpy", "torch", "mujoco", "opencv-python-headless", "scipy")


@lru_cache(maxsize=1)
def cpuinfo() -> tuple[str, list[str]]:
    """The CPU's model name and which of ``ISA_FLAGS`` it has."""
    model, flags = "", set()
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key in ("model name", "Hardware", "CPU part") and not model:
                    model = value.strip()
                elif key in ("flags", "Features") and not flags:
                    flags = set(value.split())
                if model and flags:
                    break
    except OSError:
        pass
    return model or os.uname().machine, [f for f in ISA_FLAGS if f in flags]


def _os_release() -> str:
    try:
        with open("/etc/os-release", encoding="utf-8") as f:
            for line in f:
                if line.startswith("PRETTY_NAME="):
                    return line.split("=", 1)[1].strip().strip('"')
    except OSError:
        pass
    return ""


@lru_cache(maxsize=1)
def _machine() -> dict[str, Any]:
    model, flags = cpuinfo()
    u = os.uname()
    return {
        "cpu": model,
        "isa": flags,
        "cpus": os.cpu_count(),
        "machine": u.machine,
        "os": _os_release() or u.sysname,
        "kernel": f"{u.sysname} {u.release}",
        "python": sys.version.split()[0],
    }


def platform_info() -> dict[str, Any]:
    """CPU model, ISA flags, core count, OS, kernel, Python (read once), and the settings in
    ``ENV_KEYS`` as they are now (the kernel cap sets some of them at the start of a run)."""
    return {**_machine(), "env": {k: os.environ[k] for k in ENV_KEYS if k in os.environ}}


def package_builds(components: list[dict[str, Any]]) -> dict[str, str]:
    """The versions of the numeric packages (``VERSIONED``) that the run's stages import, from their key components."""
    out: dict[str, str] = {}
    for c in components:
        for dist, version in (c.get("packages") or {}).items():
            if dist in VERSIONED:
                out[dist] = version
    return dict(sorted(out.items()))
