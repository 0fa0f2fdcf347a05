"""``python -m palmcast.engine`` is the ``palmcast`` command."""

from palmcast.engine.cli import main

main()
