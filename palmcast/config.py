"""Building config dataclasses from plain parameter dicts, strictly."""

from __future__ import annotations

from dataclasses import fields
from typing import Any, TypeVar

__all__ = ["strict_from_dict"]

C = TypeVar("C")


def strict_from_dict(cls: type[C], d: dict[str, Any], error: type[Exception], what: str) -> C:
    """``cls(**d)``, but a key ``cls`` has no field for raises ``error`` naming it and the valid keys."""
    names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(d) - names)
    if unknown:
        raise error(f"unknown {what} {unknown}; valid: {sorted(names)}")
    return cls(**d)
