"""Packs: an artifact's small files travel to a remote as a few large objects, not one each.

Every request to an object store costs the same fixed work (signing, a round trip, the server's
bookkeeping) whatever its size, so 10,000 files of 2 KB sent one by one are 10,000 requests:
the many-small-files case that makes other tools' pushes take hours. Here the files of one
artifact of at most ``SMALL`` bytes are concatenated, sorted by path, into packs of at most
``PACK_MAX`` bytes; a pack is named by the BLAKE3 of its bytes (``packs/<aa>/<digest>``), and
the artifact's entry lists, per pack, each file's path, offset and size. The files' digests are
the manifest's, so every file taken out of a pack is checked exactly as a loose object is.
Larger files, and an artifact's only small file, stay loose objects (shared between artifacts
that hold the same bytes).
"""

from __future__ import annotations

import os
from typing import Any

import blake3

SMALL = 256 << 10  # a file of at most this many bytes goes into a pack
PACK_MAX = 64 << 20  # the bytes of one pack


def pack_name(digest: str) -> str:
    return f"packs/{digest[:2]}/{digest}"


def plan(files: dict[str, tuple[int, str]]) -> list[list[str]]:
    """The paths of ``files`` (``{rel: (size, digest)}``) to pack, grouped into packs (none when
    fewer than two files are small)."""
    small = sorted(r for r, (size, _d) in files.items() if size <= SMALL)
    if len(small) < 2:
        return []
    groups: list[list[str]] = [[]]
    total = 0
    for r in small:
        size = files[r][0]
        if groups[-1] and total + size > PACK_MAX:
            groups.append([])
            total = 0
        groups[-1].append(r)
        total += size
    return groups


class Mismatch(ValueError):
    """A local file's bytes differ from its manifest digest (never uploaded)."""


def build(base: str, rels: list[str], files: dict[str, tuple[int, str]]) -> tuple[str, bytes, list[list[Any]]]:
    """(the pack's name, its bytes, its index ``[[rel, offset, size], ...]``); every file is checked
    against its digest as it is read."""
    parts: list[bytes] = []
    index: list[list[Any]] = []
    off = 0
    for r in rels:
        with open(os.path.join(base, r), "rb") as f:
            b = f.read()
        if len(b) != files[r][0] or blake3.blake3(b).hexdigest() != files[r][1]:
            raise Mismatch(r)
        parts.append(b)
        index.append([r, off, len(b)])
        off += len(b)
    data = b"".join(parts)
    return pack_name(blake3.blake3(data).hexdigest()), data, index


def index_problem(packs: Any, files: dict[str, tuple[int, str]]) -> str | None:
    """What is wrong with an entry's ``packs`` (``{name: [[rel, offset, size], ...]}``), if anything."""
    if not isinstance(packs, dict):
        return "'packs' is not a mapping"
    seen: set[str] = set()
    for name, idx in packs.items():
        if not isinstance(name, str) or not name.startswith("packs/") or ".." in name or not isinstance(idx, list):
            return f"pack {name!r} is malformed"
        for e in idx:
            ok = (isinstance(e, list) and len(e) == 3 and isinstance(e[0], str) and isinstance(e[1], int)
                  and isinstance(e[2], int) and e[1] >= 0 and e[0] in files and files[e[0]][0] == e[2] and e[0] not in seen)
            if not ok:
                return f"pack {name!r} lists {e!r}, which the manifest does not name with that size"
            seen.add(e[0])
    return None


def unpack(data: bytes, index: list[list[Any]], files: dict[str, tuple[int, str]]) -> list[tuple[str, bytes | None]]:
    """Each file of a pack with its bytes, or None where they differ from the manifest digest."""
    out: list[tuple[str, bytes | None]] = []
    for rel, off, size in index:
        b = data[off:off + size]
        out.append((rel, b if len(b) == size and blake3.blake3(b).hexdigest() == files[rel][1] else None))
    return out
