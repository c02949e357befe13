#!/usr/bin/env bash
# Multi-grasp v5 (docs/MODELS.md): v4 fine-tuned with the procedural tools' physics labels added -- 600 generated
# tool scenes (1-4 tools each, every candidate executed: successes +1, failures -1) beside the shared sim scenes and
# the Cornell crops; then v4's validation-only opening choice and score calibration (scripts/multigrasp_finish.sh).
# About 20 min of data, 20 min of training and 25 min of choices on 2 cores.
# Usage: bash scripts/train_v5.sh [SEED]        (from any directory; writes runs/v5/multigrasp-sSEED/, models untouched:
# v5 was measured on validation only and not shipped, docs/MODELS.md "v5")
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
seed=${1:-0}
run=runs/v5/multigrasp-s$seed
mkdir -p "$run"
# tool physics labels (resumable; objects 0-899 are the random_urdfs ids the generator may add, none with --tools 1)
"$PY" -m sim generate --out runs/sim-tools --scenes 600 --min-objects 1 --max-objects 4 --objects 0-899 --seed 3 \
    --tools 1.0 --physics randomised --workers 2 --quiet
# v4's weights with its opening scale and score map dropped: validation during training measures raw outputs
"$PY" -m grasp_cli calibrate --checkpoint "${INIT:-models/checkpoints/multigrasp.pt}" --reset \
    --out "$run/init.pt" > /dev/null
"$PY" -m grasp_cli train --model multigrasp --init "$run/init.pt" \
    --data ../shared/data/sim-scenes runs/sim-tools ../shared/data/cornell-crops --data-repeat 1 4 1 \
    --lr 3e-4 --epochs 2 --warmup-epochs 0.1 --augment '{"scale_range": [0.6, 1.6]}' \
    --threads "${THREADS:-2}" --seed "$seed" --out "$run"
bash scripts/multigrasp_finish.sh "$run" 5
