"""A checked frame around the engine's ``marshal`` files (checked artifacts, tree digests, stamps).

``marshal.loads`` trusts the counts it reads: one damaged byte that turns into ``[`` declares a
list of up to 2**31 items, which it allocates before reading a single one (100 bytes of ``[``
hung ``status`` for minutes, or raised ``MemoryError`` under a memory limit). So every marshal
file the engine writes is ``MAGIC + length (8 bytes) + CRC-32 (4 bytes) + payload``, and a reader
decodes the payload only when its length and CRC match: any other file reads as damaged (one
warning, the cache rebuilt). CRC-32 catches every burst of up to 32 bits and all but 2**-32 of
other damage, at about 5 GB/s (``zlib`` is the one import; no ``blake3`` in the front door).
"""

from __future__ import annotations

import zlib

MAGIC = b"PCMF1\n"
TAIL = len(MAGIC) + 12


def frame(payload: bytes) -> bytes:
    """The bytes to write for ``payload``."""
    return payload + MAGIC + len(payload).to_bytes(8, "little") + zlib.crc32(payload).to_bytes(4, "little")


def unframe(raw: bytes | memoryview) -> memoryview | None:
    """The payload of a framed file's bytes ``raw`` (None when the frame is not whole): a view
    into ``raw`` (release it before closing a mapping it was taken from)."""
    view = raw if isinstance(raw, memoryview) else memoryview(raw)
    size = len(view) - TAIL
    if size < 0 or view[size:size + len(MAGIC)] != MAGIC:
        return None
    n = int.from_bytes(view[size + len(MAGIC):size + len(MAGIC) + 8], "little")
    crc = int.from_bytes(view[size + len(MAGIC) + 8:], "little")
    payload = view[:size]
    if n != size or zlib.crc32(payload) != crc:
        payload.release()
        return None
    return payload
