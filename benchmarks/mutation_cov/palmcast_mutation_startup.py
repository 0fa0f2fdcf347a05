"""Started from a .pth line in every Python process of a coverage-map run (benchmarks/mutation.py --map).

It starts coverage.py with the run's config (``PALMCAST_MUTATION_RC``) and names what it records
after the test that is running (``PALMCAST_MUTATION_CTX``, set by the ``mutation_ctx`` pytest
plugin and inherited by every subprocess and forked worker the test starts). A forked child gets
a fresh Coverage object from coverage's own ``patch = fork``; the hook below, registered after
it, gives that object the test's name again.
"""

import os

import coverage

coverage.process_startup()
_cov = coverage.Coverage.current()


def _name() -> None:
    cov = coverage.Coverage.current()
    if cov is not None:
        cov.switch_context(os.environ.get("PALMCAST_MUTATION_CTX", ""))


if _cov is not None:
    _name()
    os.register_at_fork(after_in_child=_name)
