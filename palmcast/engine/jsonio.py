"""JSON files the engine keeps: disposable caches and the records it must not lose (and the
reader of the caches it keeps as ``marshal``).

Caches (stat, code, packages, spec) are an optimisation: one that cannot be read,
or that holds valid JSON of the wrong shape, is discarded with one warning line
and rebuilt; one that cannot be written (disk full, read-only tree) is skipped
with one warning line. Records (run records, the latest index, manifests) are
written atomically: a failed write leaves the previous file and no ``.tmp``.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

# write_atomic is imported from here too: every record and cache is written through it
from palmcast.engine.atomic import write_atomic

_warned: set[str] = set()


def warn(path: Path | str, problem: str) -> None:
    """One ``palmcast: warning:`` line per file and process."""
    key = os.fspath(path)
    if key in _warned:
        return
    _warned.add(key)
    print(f"palmcast: warning: {key}: {problem}", file=sys.stderr)


MAX_JSON_BYTES = 256 << 20  # no file the engine keeps is near this; a larger one is damage, not data


def loads(raw: bytes | str) -> Any:
    """``json.loads`` with bounds: ``ValueError`` for a text over ``MAX_JSON_BYTES`` and for one
    nested deeper than the parser can follow (the interpreter's recursion limit, about 1,000
    levels: 100,000 ``[`` raised ``RecursionError`` from status, run, gc, runs and diff)."""
    if len(raw) > MAX_JSON_BYTES:
        raise ValueError(f"larger than {MAX_JSON_BYTES >> 20} MiB")
    try:
        return json.loads(raw)
    except RecursionError:
        raise ValueError("nested too deeply") from None


def read_file(path: Path) -> Any:
    """The JSON file at ``path``, read with ``loads``'s bounds (the size checked before reading)."""
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size > MAX_JSON_BYTES:
            raise ValueError(f"larger than {MAX_JSON_BYTES >> 20} MiB")
        return loads(f.read(MAX_JSON_BYTES + 1))


def read_cache(path: Path | None, valid: Callable[[Any], bool]) -> Any | None:
    """The cache at ``path`` if it exists and ``valid`` accepts it; None otherwise.

    A missing file is silent; an unreadable or wrong-shaped one is reported once
    and treated as missing (the caller rebuilds it).
    """
    return _read_decoded(path, valid, _read_bounded, loads,
                         (ValueError, TypeError, KeyError, IndexError, AttributeError, RecursionError))


def read_marshal_cache(path: Path | None, valid: Callable[[Any], bool]) -> Any | None:
    """``read_cache`` for a cache the engine ``marshal``-s (tree digests, checked artifacts):
    the same silence for a missing file and one warning for an unreadable or wrong-shaped one.
    The file is mapped, not read (a 29 MB tree cache took 46–99 ms to read and decode, 22 ms
    mapped: no fresh buffer to fault in and copy into); the engine replaces its caches by
    rename, never in place, so a mapped file stays whole."""
    import marshal

    from palmcast.engine.framed import unframe

    def decode(raw: Any) -> Any:
        view = memoryview(raw)
        payload = None
        try:
            payload = unframe(view)  # a damaged file is never decoded: marshal trusts the counts it reads
            if payload is None:
                raise ValueError("not a whole frame")
            return marshal.loads(payload)
        finally:  # before the mapping is closed: it cannot close while a view of it is alive
            if payload is not None:
                payload.release()
            view.release()

    return _read_decoded(path, valid, _mapped, decode, (ValueError, EOFError, TypeError))


def _read_bounded(path: Path) -> bytes:
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size > MAX_JSON_BYTES:
            return b"\x00"  # decodes as damaged: one warning, the cache rebuilt
        return f.read()


def _mapped(path: Path) -> Any:
    """The file's bytes mapped read-only (``b""`` for an empty file, which cannot be mapped)."""
    import mmap

    with open(path, "rb") as f:
        try:
            return mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:
            return b""


def _read_decoded(path: Path | None, valid: Callable[[Any], bool], raw_of: Callable[[Path], Any],
                  decode: Callable[[Any], Any], errors: tuple[type[Exception], ...]) -> Any | None:
    """What both cache readers share: silence for a missing file, one warning for an unreadable
    one, and one for contents that do not decode (``errors``) or that ``valid`` refuses."""
    if path is None:
        return None
    try:
        raw = raw_of(path)
    except FileNotFoundError:
        return None
    except OSError as e:
        warn(path, f"cache unreadable ({e.strerror}); rebuilding it")
        return None
    try:
        data = decode(raw)
        ok = valid(data)
    except errors:
        ok = False
    finally:
        if raw.__class__ is not bytes:  # a mapping
            raw.close()
    if not ok:
        warn(path, "damaged cache discarded; rebuilding it")
        return None
    return data


def write_cache(path: Path | None, obj: Any) -> bool:
    """Best-effort cache write: a failure is one warning line, never an error."""
    return write_cache_bytes(path, json.dumps(obj, separators=(",", ":")))


def write_cache_bytes(path: Path | None, data: str | bytes) -> bool:
    """``write_cache`` of data already serialised."""
    if path is None:
        return False
    try:
        write_atomic(path, data)
        return True
    except OSError as e:
        warn(path, f"cache not saved ({e.strerror}); the next command recomputes it")
        return False


def is_str_map(d: Any, value: Callable[[Any], bool]) -> bool:
    """Whether ``d`` is a dict of str -> values that ``value`` accepts."""
    return isinstance(d, dict) and all(isinstance(k, str) and value(v) for k, v in d.items())
