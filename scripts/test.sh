#!/usr/bin/env bash
# Install, then run the whole test suite (slow tests included).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# Whole files go to the two workers, longest first (tests/conftest.py orders them), and the
# slowest tests are printed at the end.
exec .venv/bin/python -m pytest -n 2 --dist loadfile --no-loadscope-reorder --timeout 900 --durations=25 "$@"
