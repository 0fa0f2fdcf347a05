"""The SIMD level of the numeric libraries' kernels during a build: capped at x86-64-v3 by default.

numpy, OpenBLAS, torch (ATen, MKL, oneDNN), OpenCV and Mesa's llvmpipe each choose their
kernels when they load, from the CPU's extensions; kernels of another width or with FMA sum
in another order, so an AVX-512 CPU computes other low bits than an AVX2 one under the same
keys, and trial outcomes move (docs/findings/2026-12-17-cpu-spread.md). ``palmcast run`` and
``verify --recompute`` therefore ask each library, through the variable it reads at load time,
for the kernels of x86-64-v3 (AVX2 + FMA), on a CPU that has them. On an AVX2 CPU that changes
nothing (``benchmarks/cpu_spread.py``, row ``cap=X86_V3``: every digest equal); on an AVX-512
CPU it should give an AVX2 CPU's bytes, which no machine here could check.

A variable the environment already sets is left as it is, and ``--kernels native`` sets none.
MuJoCo has no such choice: its wheel runs one build on every x86-64 CPU. What the building
process had is in each manifest's ``platform.env`` (the run record's: the runner's).
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

MODES = ("x86-64-v3", "native")
DEFAULT = "x86-64-v3"
# each library's own variable, read once when it loads: the cap at AVX2 + FMA
X86_64_V3 = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # numpy's dispatch targets above X86_V3
    "OPENBLAS_CORETYPE": "Haswell",  # numpy's OpenBLAS (DYNAMIC_ARCH)
    "ATEN_CPU_CAPABILITY": "avx2",  # torch's ATen kernels
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",  # torch's BLAS
    "ONEDNN_MAX_CPU_ISA": "AVX2",  # torch's convolutions (oneDNN's JIT)
    "OPENCV_CPU_DISABLE": "AVX512-SKX,AVX512-CLX,AVX_VNNI",  # OpenCV's dispatched loops (its names: AVX512_SKX is ignored)
    "LP_NATIVE_VECTOR_WIDTH": "256",  # llvmpipe (EGL rendering)
}
NEEDS = frozenset({"avx2", "fma"})


def settings(mode: str, machine: str, isa: list[str]) -> dict[str, str]:
    """The variables ``mode`` asks for on a CPU of ``machine`` with extensions ``isa`` (none below the cap)."""
    if mode == "native" or machine not in ("x86_64", "AMD64") or not NEEDS <= set(isa):
        return {}
    return dict(X86_64_V3)


def apply(mode: str, environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Set ``mode``'s variables that ``environ`` (default ``os.environ``) lacks; returns those set.

    Call before any worker loads numpy or torch: the local executor's workers inherit the
    runner's environment; a Ray task is handed ``PALMCAST_KERNELS`` and applies it for its
    node's own CPU before the stage starts.
    """
    from palmcast.engine.platform_info import cpuinfo

    env = os.environ if environ is None else environ
    _, isa = cpuinfo()
    chosen = {k: v for k, v in settings(mode, os.uname().machine, isa).items() if k not in env}
    env.update(chosen)
    env["PALMCAST_KERNELS"] = mode  # forwarded to Ray tasks, which apply it for their own node's CPU
    return chosen
