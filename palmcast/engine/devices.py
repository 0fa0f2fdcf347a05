"""The ``device`` parameter type: checked at plan time, before any stage runs.

A parameter declared ``device`` under a stage's ``types:`` (features.device,
train.device, evaluate.device) is one of ``auto`` (CUDA when there is one, else
the CPU), ``cpu``, ``cuda`` or ``cuda:N``; anything else is refused by the types
check like any other bad value. ``palmcast run`` also refuses a device that the
machine that builds the stage lacks, with one line naming the parameter:

- with the local executor, the GPUs torch sees here (``CUDA_VISIBLE_DEVICES``
  as the workers inherit it);
- with ``--executor ray``, a Ray task sees only the GPUs it reserves, so the
  stage must declare ``resources: {gpus: ...}`` covering the index; that some
  node has them is then the executor's placement check (``resources.unplaceable``).

``auto`` and ``cpu`` never need a look at the machine. For ``cuda`` and
``cuda:N`` the local look runs torch in a subprocess (once per process): the
engine never imports torch (import contract, and its ~1 s import), and a driver
that had initialised CUDA could not hand CUDA to the workers it forks.
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys
from typing import Any

DEVICE_RE = r"^\s*(?i:auto|cpu|cuda|cuda:\d+)\s*$"
DEVICE_CHOICES = "auto, cpu, cuda or cuda:N"
_NAME = re.compile(DEVICE_RE)
PROBE_TIMEOUT_S = 120.0
# What the probe prints: torch's version, the CUDA it was built with, the GPUs it sees.
_PROBE = ("import json, torch\n"
          "n = torch.cuda.device_count() if torch.cuda.is_available() else 0\n"
          "print(json.dumps({'torch': torch.__version__, 'cuda': torch.version.cuda, 'count': n}))\n")


def normal(value: Any) -> str | None:
    """The device name in lower case, or None when ``value`` is not one."""
    return value.strip().lower() if isinstance(value, str) and _NAME.match(value) else None


def needs_gpu(value: Any) -> bool:
    """Whether ``value`` asks for a GPU (``cuda``, ``cuda:N``); ``auto`` falls back to the CPU."""
    name = normal(value)
    return name is not None and name.startswith("cuda")


def index(name: str) -> int:
    """``cuda`` -> 0 (the current device), ``cuda:N`` -> N."""
    return int(name.split(":")[1]) if ":" in name else 0


def _torch_build() -> tuple[str, str | None] | None:
    """(torch's version, the CUDA it was built with or None) from its version.py, without importing it.

    None when torch is not installed; ("?", "?") when version.py does not read as expected.
    """
    import importlib.util
    from pathlib import Path

    try:
        spec = importlib.util.find_spec("torch")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    try:
        text = (Path(next(iter(spec.submodule_search_locations))) / "version.py").read_text(encoding="utf-8")
    except OSError:
        return "?", "?"
    version = re.search(r"^__version__\s*(?::[^=]*)?=\s*['\"]([^'\"]+)['\"]", text, re.M)
    cuda = re.search(r"^cuda\s*(?::[^=]*)?=\s*(None|['\"]([^'\"]*)['\"])\s*$", text, re.M)
    if version is None or cuda is None:
        return "?", "?"
    return version[1], (None if cuda[1] == "None" else cuda[2])


@functools.cache
def local_cuda() -> tuple[int, str]:
    """(CUDA devices torch sees on this machine, how torch was found).

    A CPU-only or absent torch is known from its files; otherwise torch counts the GPUs in a subprocess.
    """
    build = _torch_build()
    if build is None:
        return 0, "torch is not installed"
    if build[1] is None:
        return 0, f"torch {build[0]} is built without CUDA"
    import subprocess

    env = {k: v for k, v in os.environ.items() if not k.startswith("PALMCAST_")}
    try:
        p = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, env=env,
                           timeout=PROBE_TIMEOUT_S, check=False)
    except (OSError, subprocess.TimeoutExpired) as e:
        return 0, f"torch could not be asked ({type(e).__name__})"
    if p.returncode != 0:
        last = (p.stderr.strip().splitlines() or ["no output"])[-1][:160]
        return 0, f"torch does not load here ({last})"
    info = json.loads(p.stdout.strip().splitlines()[-1])
    if info["cuda"] is None:
        return 0, f"torch {info['torch']} is built without CUDA"
    return int(info["count"]), f"torch {info['torch']}, CUDA {info['cuda']}"


def cpu_only_note(spec: Any, profile: str, params: Any) -> str | None:
    """The note ``run`` prints when a profile marked ``sized_for_gpu`` (itself or a profile it extends)
    is planned on a machine where torch sees no CUDA device and some ``device`` parameter is ``auto``."""
    chain, p = [], profile
    while p is not None and p in spec.profiles and p not in chain:
        chain.append(p)
        p = spec.profiles[p].get("extends")
    marked = next((spec.profiles[q].get("sized_for_gpu") for q in chain if spec.profiles[q].get("sized_for_gpu") is not None), None)
    if not marked or not _has_auto(params):
        return None
    count, torch_is = local_cuda()
    if count:
        return None
    return (f"note: profile '{profile}' is sized for a GPU (sized_for_gpu in pipeline.yaml) but torch sees no CUDA "
            f"device here ({torch_is}): its device: auto stages run on the CPU, many times slower "
            "(docs/model.md, \"Devices\")")


def _has_auto(params: Any, key: str = "") -> bool:
    if isinstance(params, dict):
        return any(_has_auto(v, k) for k, v in params.items())
    return key == "device" and normal(params) == "auto"


def local_problem(value: str) -> str | None:
    """Why this machine cannot give the requested device (None: it can, or no GPU was asked for)."""
    if not needs_gpu(value):
        return None
    name = normal(value)
    assert name is not None
    count, torch_is = local_cuda()
    if count == 0:
        return f"{name} requested but torch sees no CUDA device ({torch_is}); use auto or cpu"
    if index(name) >= count:
        return (f"{name} requested but torch sees {count} CUDA device(s), cuda:0 to cuda:{count - 1} "
                f"({torch_is}); use one of them, auto or cpu")
    return None


def ray_problem(value: str, gpus: float, stage: str) -> str | None:
    """Why a Ray task of ``stage`` reserving ``gpus`` GPUs cannot use the requested device (None: it can)."""
    if not needs_gpu(value):
        return None
    name = normal(value)
    assert name is not None
    seen = int(gpus) if float(gpus).is_integer() else int(gpus) + 1  # a fraction of a GPU is one visible GPU
    if seen == 0:
        return (f"{name} requested but stage {stage} reserves no GPU (a Ray task sees only the GPUs its stage "
                f"declares); add resources: {{gpus: 1}} to stage {stage} in pipeline.yaml, or use auto or cpu")
    if index(name) >= seen:
        return (f"{name} requested but stage {stage} reserves {seen} GPU(s) per task, seen as cuda:0 to "
                f"cuda:{seen - 1}; raise its resources: gpus or use cuda")
    return None
