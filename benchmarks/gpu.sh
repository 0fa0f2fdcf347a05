#!/usr/bin/env bash
# The GPU figures of docs/benchmarks.md ("GPU") as one short run: about 5 minutes on one
# H100-class GPU. Prints the device, samples/s and images/s, peak memory, the ratios
# against the baselines measured in the same run, and the determinism check.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
"$PY" benchmarks/train.py --device cuda --sizes smoke,paper --steps 50 --epochs 3 --determinism
"$PY" benchmarks/train.py --device cuda --sizes paper --steps 50 --epochs 3 --compile
"$PY" benchmarks/features.py --device cuda --images 2048 --configs mobilenet_v2:224,resnet50:224 --repeats 3
