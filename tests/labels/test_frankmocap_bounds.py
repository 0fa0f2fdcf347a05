"""Pickle bombs: crafted array shapes are refused with one FrankMocapError line, never a MemoryError."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
from numpy._core import multiarray

from palmcast.hands import FrankMocapError, safe_load


class _Reduce:
    def __init__(self, *reduce: object) -> None:
        self.reduce = reduce

    def __reduce__(self) -> tuple:
        return self.reduce


BOMBS = {
    "ndarray-call": _Reduce(np.ndarray, ((2**40,), "u1")),
    "reconstruct-shape": _Reduce(multiarray._reconstruct, (np.ndarray, (2**40,), b"b")),
    "object-setstate": _Reduce(multiarray._reconstruct, (np.ndarray, (0,), b"b"), (1, (2**40,), np.dtype("O"), False, [1])),
}


@pytest.mark.parametrize("name", sorted(BOMBS))
def test_huge_arrays_are_refused_naming_the_file(tmp_path: Path, name: str) -> None:
    p = tmp_path / "00000_prediction_result.pkl"
    p.write_bytes(pickle.dumps({"pred_output_list": [BOMBS[name]]}, protocol=2))
    with pytest.raises(FrankMocapError, match=r"00000_prediction_result\.pkl: .*(bound|object arrays)"):
        safe_load(p)


def test_arrays_within_the_bound_still_load(tmp_path: Path) -> None:
    p = tmp_path / "x.pkl"
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    p.write_bytes(pickle.dumps({"a": a, "n": np.ndarray((2, 2), "u1") * 0}, protocol=2))
    out = safe_load(p)
    assert np.array_equal(out["a"], a) and type(out["a"]) is np.ndarray and out["n"].shape == (2, 2)
