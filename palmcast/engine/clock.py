"""UTC timestamps for run ids and records, without importing ``datetime`` (a no-op run's only use of it).

The strings are those ``datetime.now(UTC)`` gave: ``isoformat(timespec="milliseconds")`` and
``strftime("%Y%m%dT%H%M%S%fZ")`` (tested against them).
"""

from __future__ import annotations

import time


def _split(ns: int | None) -> tuple[time.struct_time, int]:
    ns = time.time_ns() if ns is None else ns
    return time.gmtime(ns // 1_000_000_000), ns % 1_000_000_000 // 1000


def utc_iso_ms(ns: int | None = None) -> str:
    """``2026-12-17T16:38:19.977+00:00``"""
    t, us = _split(ns)
    return time.strftime("%Y-%m-%dT%H:%M:%S", t) + f".{us // 1000:03d}+00:00"


def utc_stamp_us(ns: int | None = None) -> str:
    """``20261217T163819977123Z``"""
    t, us = _split(ns)
    return time.strftime("%Y%m%dT%H%M%S", t) + f"{us:06d}Z"
