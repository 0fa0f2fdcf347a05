"""Every exception class the study library defines derives from `palmcast.errors.PalmcastError`."""

import importlib
import inspect
import pkgutil

import palmcast
from palmcast.errors import PalmcastError

# Temporary: replaced by `palmcast run --sweep` (issue 18); not part of the study's rooms.
NOT_YET = {"palmcast.probes.seed_study"}


def _study_modules() -> list[str]:
    names = []
    for info in pkgutil.walk_packages(palmcast.__path__, "palmcast."):
        if info.name.startswith("palmcast.engine") or info.name in NOT_YET:
            continue
        names.append(info.name)
    return names


def test_every_study_exception_derives_from_the_root():
    defined = {}
    for name in _study_modules():
        module = importlib.import_module(name)
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if issubclass(cls, BaseException) and cls.__module__ == name:
                defined[f"{name}.{cls.__name__}"] = cls
    assert len(defined) >= 30, sorted(defined)  # the rooms' errors, not an empty walk
    strays = sorted(k for k, c in defined.items() if not issubclass(c, PalmcastError))
    assert strays == [], strays


def test_value_errors_stay_value_errors():
    # callers (and tests) that catch ValueError keep working
    from palmcast.deploy.errors import DeployInputError
    from palmcast.hands.frankmocap import FrankMocapError, UnsafePickleError
    from palmcast.world.objects import ObjectError

    for cls in (DeployInputError, FrankMocapError, UnsafePickleError, ObjectError):
        assert issubclass(cls, PalmcastError) and issubclass(cls, ValueError)
