"""Leases: the keys a running plan uses, which ``gc`` must not remove.

A run writes ``artifacts/.leases/<pid>.<nonce>.json`` (its unit keys) and holds
an exclusive ``flock`` on it until it ends; the kernel drops the lock when the
process dies, so a lease of a killed run is recognised as stale, never trusted
by guessing from PIDs. ``gc`` takes ``artifacts/.leases/gc.lock`` exclusively for
its whole collection, and a run takes it shared while it writes its lease, so
either gc sees the lease, or the run starts after gc finished (and its reuse
checks see the store gc left).
"""

from __future__ import annotations

import fcntl
import json
import os
import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from palmcast.engine.jsonio import loads, warn


def _dir(store: Any) -> Path:
    return Path(store.base) / ".leases"


@contextmanager
def _gc_lock(store: Any, mode: int) -> Iterator[None]:
    d = _dir(store)
    d.mkdir(parents=True, exist_ok=True)
    fd = os.open(d / "gc.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, mode)
        yield
    finally:
        os.close(fd)


def take_lease(owner: object, store: Any, keys: set[str]) -> Callable[[], None]:
    """Protect ``keys`` from gc while ``owner`` lives (or until the returned release is called)."""
    with _gc_lock(store, fcntl.LOCK_SH):
        path = _dir(store) / f"{os.getpid()}.{os.urandom(4).hex()}.json"
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            os.write(fd, json.dumps(sorted(keys)).encode())
        except BaseException as e:
            os.close(fd)
            os.unlink(path)
            if isinstance(e, OSError):
                from palmcast.engine.atomic import named

                raise named(e, path) from None
            raise

    def release(fd: int = fd, path: Path = path) -> None:
        try:
            os.unlink(path)
        except OSError:
            pass
        try:
            os.close(fd)
        except OSError:
            pass

    return weakref.finalize(owner, release)  # called once: explicitly, or when the owner goes


@contextmanager
def leased_keys(store: Any) -> Iterator[set[str]]:
    """The keys of every live lease, with gc's lock held (no new lease appears meanwhile);
    stale leases (their run died) are removed."""
    with _gc_lock(store, fcntl.LOCK_EX):
        keys: set[str] = set()
        d = _dir(store)
        for e in sorted(os.scandir(d), key=lambda e: e.name):
            if not e.name.endswith(".json"):
                continue
            try:
                fd = os.open(e.path, os.O_RDONLY)
            except OSError:
                continue
            try:
                try:
                    fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
                except BlockingIOError:  # held: the run is alive
                    try:
                        data = loads(os.read(fd, 1 << 30) or b"[]")
                    except ValueError:
                        data = None
                    if not isinstance(data, list):
                        warn(e.path, "unreadable lease of a running plan; gc keeps everything")
                        raise _KeepAll from None
                    keys.update(k for k in data if isinstance(k, str))
                else:
                    os.unlink(e.path)  # nobody holds it: its run is gone
            finally:
                os.close(fd)
        yield keys


class _KeepAll(Exception):
    pass


def protected(store: Any) -> Any:
    """Context manager: the set of leased keys, or None when gc must keep everything."""
    @contextmanager
    def cm() -> Iterator[set[str] | None]:
        try:
            with leased_keys(store) as keys:
                yield keys
        except _KeepAll:
            yield None
    return cm()
