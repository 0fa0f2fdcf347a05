"""Issue 34: a pickle opcode that declares more bytes than the file holds (BINBYTES8, BYTEARRAY8:
an 8-byte length the C unpickler allocates before it reads) is one FrankMocapError line naming
the file, never a bare MemoryError. Failed on the main of the issue's date."""

from __future__ import annotations

import pickle
import struct
from pathlib import Path

import pytest

from palmcast.hands import FrankMocapError, safe_load

OPCODES = {"BINBYTES8": pickle.BINBYTES8, "BYTEARRAY8": pickle.BYTEARRAY8}


@pytest.mark.timeout(60)
@pytest.mark.parametrize("declared", [2**40, 2**50, 2**62])
@pytest.mark.parametrize("op", sorted(OPCODES))
def test_a_declared_length_beyond_the_file_is_one_line(tmp_path: Path, op: str, declared: int) -> None:
    p = tmp_path / "00000_prediction_result.pkl"
    p.write_bytes(b"\x80\x05" + OPCODES[op] + struct.pack("<Q", declared) + b"abc" + pickle.STOP)
    with pytest.raises(FrankMocapError, match=r"00000_prediction_result\.pkl: (corrupt|truncated or corrupt) pickle \(.*(declares|truncated)") as e:
        safe_load(p)
    assert "\n" not in str(e.value)


def test_the_same_opcodes_with_honest_lengths_still_load(tmp_path: Path) -> None:
    p = tmp_path / "x.pkl"
    p.write_bytes(pickle.dumps({"a": b"x" * 10, "b": bytearray(b"yz")}, protocol=5))
    assert safe_load(p) == {"a": b"x" * 10, "b": bytearray(b"yz")}
