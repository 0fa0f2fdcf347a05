"""One file written whole or not at all (only ``os``: the front door, fastpath.py, uses it too)."""

from __future__ import annotations

import os


def named(e: OSError, path: str | os.PathLike[str]) -> OSError:
    """``e`` with ``path`` as its file name when it has none: a write() or close() that fails for a
    full disk raises ENOSPC without one, and the line said only "No space left on device"."""
    if e.filename is None and e.errno is not None:
        return OSError(e.errno, e.strerror, os.fspath(path))
    return e


def write_atomic(path: str | os.PathLike[str], text: str | bytes) -> None:
    """Write ``text`` to ``path`` through a temporary file and one rename; on failure
    remove the temporary file and re-raise (the old file, if any, is untouched)."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = f"{path}.{os.getpid()}.tmp"
    try:
        with open(tmp, "wb" if isinstance(text, bytes) else "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError):
            raise named(e, path) from None
        raise
