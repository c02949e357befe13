#!/usr/bin/env bash
# Multi-grasp v6 (docs/MODELS.md): v5's recipe with its generated scenes labelled by the fingers the cell's Baxter
# has (a 16 mm closed gap, 6 mm above the table: sim generate --closed-gap/--tip-clearance): v5's 600 tool scenes
# (seed 3: the same scenes and candidates, only the outcomes differ) and 400 scenes of random_urdfs 0-799 (the
# validation objects 800-899 stay out).  About 40 min of data and 50 min of training and choices on 2 cores.
# Usage: bash scripts/train_v6.sh [SEED]        (from any directory; writes runs/v6/multigrasp-sSEED/, models untouched)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
seed=${1:-0}
cell=(--closed-gap 0.016 --tip-clearance 0.006 --physics randomised --quiet)
"$PY" -m sim generate --out runs/sim-tools-cell --scenes 600 --min-objects 1 --max-objects 4 --objects 0-899 \
    --seed 3 --tools 1.0 "${cell[@]}"
"$PY" -m sim generate --out runs/sim-objects-cell --scenes 400 --min-objects 1 --max-objects 6 --objects 0-799 \
    --seed 4 "${cell[@]}"
bash scripts/multigrasp_tools.sh "runs/v6/multigrasp-s$seed" 6 "$seed" runs/sim-tools-cell:4 runs/sim-objects-cell:1
