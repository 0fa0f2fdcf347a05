#!/usr/bin/env bash
# Install, then run the study (smoke profile unless PROFILE says otherwise; extra
# arguments go to `palmcast run`, e.g. --set train.train.epochs=40) and print the report's path.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
profile=${PROFILE:-smoke}
.venv/bin/palmcast run --profile "$profile" -j "${JOBS:-2}" "$@"
# where this run published: a run with --set or --name publishes under its name, not the profile
name=$(.venv/bin/palmcast runs -n 1 --json | .venv/bin/python -c 'import json, sys; r = json.load(sys.stdin); print((r[0].get("name") or r[0]["profile"]) if r else "")')
case " $* " in
  *" --sweep "*) echo "sweep: see the comparison named above (reports/<sweep>/sweep.md)" ;;
  *) echo "report: $(pwd)/reports/${name:-$profile}/report.md" ;;
esac
