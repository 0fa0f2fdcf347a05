#!/usr/bin/env bash
# Install, then run the study (smoke profile unless PROFILE says otherwise; extra
# arguments go to `palmcast run`, e.g. --set train.train.epochs=40) and print the report's path.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
profile=${PROFILE:-smoke}
.venv/bin/palmcast run --profile "$profile" -j "${JOBS:-2}" "$@"
echo "report: $(pwd)/reports/$profile/report.md"
