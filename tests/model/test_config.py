"""strict_from_dict: config dataclasses refuse keys they do not have, naming the valid ones."""

from dataclasses import dataclass

import pytest

from palmcast.config import strict_from_dict


@dataclass
class _Cfg:
    a: int = 1
    b: str = "x"


class _Err(ValueError):
    pass


def test_known_keys_build_the_dataclass() -> None:
    assert strict_from_dict(_Cfg, {"a": 3}, _Err, "cfg keys") == _Cfg(a=3)


def test_unknown_keys_name_themselves_and_the_valid_ones() -> None:
    with pytest.raises(_Err, match=r"unknown cfg keys \['c'\]; valid: \['a', 'b'\]"):
        strict_from_dict(_Cfg, {"a": 3, "c": 0}, _Err, "cfg keys")
