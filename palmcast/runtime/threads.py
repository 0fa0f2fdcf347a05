"""Pin a stage's compute threads, so its numbers do not depend on the worker that runs it.

A local worker inherits every core (torch and OpenBLAS start one thread per core), a Ray
task the CPUs it reserves (Ray sets ``OMP_NUM_THREADS``). Reductions split over threads
sum in another order, so evaluate's metrics and the localisation gate's ridge differed in
their last digits between the two (issue 21). ``pin_threads(n)`` sets, in this process:

- torch's intra-op threads (``torch.set_num_threads``, which also sets MKL's and OpenMP's);
- OpenCV's threads;
- the OpenBLAS that numpy (and scipy) load, through its ``openblas_set_num_threads``
  (the library is found among those this process has mapped; the symbol carries the
  wheel's prefix and suffix, e.g. ``scipy_openblas_set_num_threads64_``).

The same ``n`` then gives the same bytes whatever the process started with
(tests/model/test_threads.py runs the stages at 1 and 2 threads).
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

_SETTERS = ("openblas_set_num_threads", "scipy_openblas_set_num_threads", "openblas_set_num_threads64_",
            "scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads_64_")


def _mapped_openblas() -> list[str]:
    """Paths of the OpenBLAS libraries this process has loaded (Linux: /proc/self/maps)."""
    seen: list[str] = []
    try:
        text = Path("/proc/self/maps").read_text()
    except OSError:
        text = ""
    for line in text.splitlines():
        fields = line.split(maxsplit=5)  # address perms offset dev inode [path]
        path = fields[5].strip() if len(fields) == 6 else ""
        name = os.path.basename(path)
        if "openblas" in name.lower() and ".so" in name and path not in seen:
            seen.append(path)
    if not seen:  # not Linux, or not yet mapped: the libraries numpy and scipy ship beside themselves
        import numpy

        site = Path(numpy.__file__).resolve().parents[1]
        seen = [str(p) for d in ("numpy.libs", "scipy.libs", "numpy/.dylibs", "scipy/.dylibs")
                for p in sorted((site / d).glob("*openblas*")) if p.is_file()]
    return seen


def set_blas_threads(n: int) -> int:
    """Set every loaded OpenBLAS to ``n`` threads; returns how many libraries were set."""
    import numpy  # noqa: F401 - numpy's OpenBLAS must be loaded to be found and set

    done = 0
    for path in _mapped_openblas():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _SETTERS:
            fn = getattr(lib, name, None)
            if fn is not None:
                fn.argtypes, fn.restype = [ctypes.c_int], None
                fn(int(n))
                done += 1
                break
    return done


def pin_threads(n: int) -> None:
    """torch, OpenCV and OpenBLAS compute with ``n`` threads in this process."""
    import cv2
    import torch

    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ValueError(f"threads={n!r}: must be an int >= 1")
    torch.set_num_threads(n)
    cv2.setNumThreads(n)
    set_blas_threads(n)


__all__ = ["pin_threads", "set_blas_threads"]
