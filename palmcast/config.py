"""Building config dataclasses from plain parameter dicts, strictly."""

from __future__ import annotations

from dataclasses import fields
from typing import Any, TypeVar

__all__ = ["check_keys", "strict_from_dict"]

C = TypeVar("C")


def check_keys(cls: type, d: dict[str, Any], error: type[Exception], what: str) -> None:
    """Raise ``error`` naming every key of ``d`` that dataclass ``cls`` has no field for, and the valid ones."""
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise error(f"unknown {what} {unknown}; valid: {sorted(names)}")


def strict_from_dict(cls: type[C], d: dict[str, Any], error: type[Exception], what: str) -> C:
    """``cls(**d)``, but a key ``cls`` has no field for raises ``error`` naming it and the valid keys."""
    check_keys(cls, d, error, what)
    return cls(**d)
