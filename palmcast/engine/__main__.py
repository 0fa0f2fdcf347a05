"""``python -m palmcast.engine`` is the ``palmcast`` command."""

from palmcast.engine.fastpath import main

main()
