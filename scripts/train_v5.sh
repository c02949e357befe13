#!/usr/bin/env bash
# Multi-grasp v5 (docs/MODELS.md): v4 fine-tuned with the procedural tools' physics labels added -- 600 generated
# tool scenes (1-4 tools each, every candidate executed: successes +1, failures -1) beside the shared sim scenes and
# the Cornell crops; then v4's validation-only opening choice and score calibration (scripts/multigrasp_tools.sh).
# About 20 min of data, 20 min of training and 25 min of choices on 2 cores.
# Usage: bash scripts/train_v5.sh [SEED]        (from any directory; writes runs/v5/multigrasp-sSEED/, models untouched:
# v5 was measured on validation only and not shipped, docs/MODELS.md "v5")
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
seed=${1:-0}
# tool physics labels (resumable; objects 0-899 are the random_urdfs ids the generator may add, none with --tools 1)
"$PY" -m sim generate --out runs/sim-tools --scenes 600 --min-objects 1 --max-objects 4 --objects 0-899 --seed 3 \
    --tools 1.0 --physics randomised --workers 2 --quiet
bash scripts/multigrasp_tools.sh "runs/v5/multigrasp-s$seed" 5 "$seed" runs/sim-tools:4
