"""The torch device a stage computes on, resolved once at the stage's start and recorded in its manifest.

A ``device`` parameter (features, train, evaluate) is one of ``auto`` (CUDA when this
torch sees a GPU, else the CPU), ``cpu``, ``cuda`` or ``cuda:N``. A requested GPU that
is absent stops ``palmcast run`` while it plans (``device`` type, palmcast/engine/devices.py);
a stage started some other way stops with one line before it reads its inputs. Results on the
CPU do not depend on this module: ``auto`` on a machine without CUDA is ``cpu``, and
nothing here changes a CPU computation (TF32, bf16 and the cuBLAS workspace are CUDA
settings only).
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch

from palmcast.errors import PalmcastError

DEVICE_CHOICES = "auto (CUDA when available, else the CPU), cpu, cuda or cuda:N"
_NAME = re.compile(r"^(auto|cpu|cuda|cuda:\d+)$")


class DeviceError(PalmcastError, ValueError):
    """A device that cannot be used, or a batch that does not fit on it; the message names the parameter."""


def check_device_name(value: Any, param: str) -> str:
    """The device name as given, if it is one of DEVICE_CHOICES (no torch call: config validation)."""
    if not isinstance(value, str) or not _NAME.match(value.strip().lower()):
        raise DeviceError(f"{param}={value!r}: not a device; valid: {DEVICE_CHOICES}")
    return value.strip().lower()


def _why_no_cuda() -> str:
    if torch.version.cuda is None:
        return f"this torch ({torch.__version__}) is built without CUDA"
    return f"torch {torch.__version__} (CUDA {torch.version.cuda}) sees no GPU"


def resolve_device(value: Any, param: str) -> torch.device:
    """``auto`` / ``cpu`` / ``cuda`` / ``cuda:N`` -> a torch.device, or one line saying why it is absent."""
    name = check_device_name(value, param)
    if name == "cpu" or (name == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise DeviceError(f"{param}={value!r}: no CUDA device here ({_why_no_cuda()}); set {param} to auto or cpu")
    index = int(name.split(":")[1]) if ":" in name else 0
    count = torch.cuda.device_count()
    if index >= count:
        raise DeviceError(f"{param}={value!r}: this machine has {count} CUDA device(s), "
                          f"cuda:0 to cuda:{count - 1}; set {param} to one of them, auto or cpu")
    return torch.device("cuda", index)


def configure(device: torch.device) -> None:
    """Process-wide settings for computing on ``device`` deterministically; nothing on the CPU.

    On CUDA: TF32 matmuls and convolutions (the float32 tensor cores), cuDNN's
    autotuner off (it may pick a different kernel per run), deterministic algorithms
    (an op without one raises instead of varying between runs) and the cuBLAS
    workspace they require (set before cuBLAS starts, hence here, before the first
    CUDA kernel).
    """
    if device.type != "cuda":
        return
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.use_deterministic_algorithms(True)
    torch.backends.cuda.matmul.fp32_precision = "tf32"
    torch.backends.cudnn.conv.fp32_precision = "tf32"
    torch.backends.cudnn.benchmark = False
    if device.index is not None:  # torch.device("cuda") means the current device
        torch.cuda.set_device(device)


def device_record(device: torch.device) -> dict[str, Any]:
    """What the manifest records about where a stage computed: device, GPU name, torch/CUDA/cuDNN versions."""
    rec: dict[str, Any] = {"device": str(device), "torch_version": torch.__version__,
                           "cuda_version": torch.version.cuda}
    if device.type == "cuda":
        rec["gpu"] = torch.cuda.get_device_name(device)
        rec["gpu_memory_gib"] = round(torch.cuda.get_device_properties(device).total_memory / 2**30, 1)
        rec["cudnn_version"] = torch.backends.cudnn.version()
    return rec


def loader_workers(device: torch.device) -> int:
    """Background workers that feed ``device``: none on the CPU (the cores compute), else half the cores, at most 8."""
    if device.type != "cuda":
        return 0
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(8, cores // 2))


@contextmanager
def fits_in_memory(device: torch.device, param: str, value: Any) -> Iterator[None]:
    """Turn CUDA's out-of-memory error into one line naming the parameter to lower."""
    try:
        yield
    except torch.OutOfMemoryError:
        where = "GPU memory"
        if device.type == "cuda":
            props = torch.cuda.get_device_properties(device)
            where = f"the {props.total_memory / 2**30:.0f} GiB of {props.name}"
        raise DeviceError(f"{param}={value}: a batch does not fit in {where}; lower {param}") from None


def peak_memory_mib(device: torch.device) -> float:
    """Peak memory so far: torch.cuda.max_memory_allocated on a GPU, the process's max RSS on the CPU."""
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


__all__ = [
    "DEVICE_CHOICES",
    "DeviceError",
    "check_device_name",
    "configure",
    "device_record",
    "fits_in_memory",
    "loader_workers",
    "peak_memory_mib",
    "resolve_device",
]
