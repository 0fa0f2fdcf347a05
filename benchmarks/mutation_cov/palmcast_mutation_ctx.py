"""pytest plugin of a coverage-map run: each test's lines are recorded under its node id, in this
process (``switch_context``) and in every process it starts (the environment variable), and each
test's outcome and duration go to ``PALMCAST_MUTATION_LOG`` (one JSON line per test)."""

import json
import os
import time

import coverage
import pytest


def _switch(name: str) -> None:
    os.environ["PALMCAST_MUTATION_CTX"] = name
    cov = coverage.Coverage.current()
    if cov is not None:
        cov.switch_context(name)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _switch(item.nodeid)
    t = time.monotonic()
    yield
    secs = time.monotonic() - t
    _switch("")
    log = os.environ.get("PALMCAST_MUTATION_LOG")
    if log:
        with open(log, "a") as f:
            f.write(json.dumps({"test": item.nodeid, "seconds": round(secs, 3),
                                "failed": bool(getattr(item, "_mutation_failed", False))}) + "\n")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if rep.failed:
        item._mutation_failed = True
