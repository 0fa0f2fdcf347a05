#!/usr/bin/env bash
# Install, then run the study (smoke profile unless PROFILE or arguments say otherwise).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
exec .venv/bin/palmcast run --profile "${PROFILE:-smoke}" -j "${JOBS:-2}" "$@"
