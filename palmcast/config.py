"""Building config dataclasses from plain parameter dicts, strictly.

:func:`build` is the one way a stage's nested parameters become typed values: every
nested dataclass field is built from its mapping the same way, unknown keys and
values of the wrong scalar type are refused, and a field's own check is reported
under the whole parameter path (``trials.execute.depth_rule: 'x' is not one of
surface, table, depth``). For that, the checks in a config dataclass's
``__post_init__`` raise messages that start with the field's name and a colon
(``"depth_rule: 'x' is not one of ..."``); :func:`build` prefixes where it sits.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from dataclasses import fields
from typing import Any, TypeVar

__all__ = ["build", "check_keys", "one_of", "strict_from_dict"]

C = TypeVar("C")

# Scalar annotations build() checks, and what it accepts for each (an int is a float; a bool is no int).
_SCALARS: dict[type, tuple[type, ...]] = {int: (int,), float: (int, float), bool: (bool,), str: (str,)}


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


def one_of(name: str, value: Any, valid: tuple[str, ...]) -> str | None:
    """The message for a value outside ``valid`` (``"name: 'x' is not one of a, b"``), or None."""
    if value in valid:
        return None
    return f"{name}: {value!r} is not one of {', '.join(valid)}"


def _scalar_ok(hint: Any, value: Any) -> bool:
    """Whether ``value`` fits a scalar annotation (``int``, ``float``, ``bool``, ``str``); others pass."""
    ok = _SCALARS.get(hint)
    if ok is None:
        return True
    return isinstance(value, ok) and not (isinstance(value, bool) and bool not in ok)


def build(cls: type[C], data: Mapping[str, Any] | C, where: str, error: type[Exception]) -> C:
    """``cls`` from the plain parameters ``data`` found at parameter path ``where``.

    Nested dataclass fields are built the same way (path ``where.field``); a
    value that already is a ``cls`` passes through. Unknown
    keys and scalars of the wrong type raise ``error`` naming the path and what
    is valid; a ``__post_init__`` check whose message starts with one of
    ``cls``'s field names is re-raised (same exception type) with ``where.`` in front.
    """
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise error(f"{where}: expected a mapping of {cls.__name__} parameters, got {data!r}")
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise error(f"{where}: unknown parameter{'s' if len(unknown) > 1 else ''} {unknown}; valid: {sorted(names)}")
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            value = build(hint, value, f"{where}.{name}", error)  # type: ignore[arg-type]
        elif not _scalar_ok(hint, value):
            article = "an" if hint.__name__[0] in "aeiou" else "a"
            raise error(f"{where}.{name}: {value!r} is not {article} {hint.__name__}")
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except Exception as e:  # a field's own check: name the whole path
        message = str(e)
        if message.split(":", 1)[0].split(".", 1)[0] in names and ":" in message:
            raise type(e)(f"{where}.{message}") from None
        raise
