#!/usr/bin/env bash
# The shipped v4 multi-grasp net (docs/MODELS.md, docs/SIM.md): v3 fine-tuned on physics-labelled sim scenes
# (successes +1, failures -1) mixed with the Cornell crops; then its opening scale chosen and its score calibrated
# on validation objects only (scripts/multigrasp_finish.sh).  About 1 h 15 min on 2 cores (training 55 min).
# Usage: bash scripts/train_v4.sh [SEED]       (from any directory)
# Writes runs/v4/multigrasp-sSEED/ (models/ is written only by a recipe's ship stage: grasp.manifest.ship).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
seed=${1:-0}
run=runs/v4/multigrasp-s$seed
"$PY" -m grasp_cli train --model multigrasp --init models/checkpoints/multigrasp-v3.pt \
    --data ../shared/data/sim-scenes ../shared/data/cornell-crops --data-repeat 2 1 \
    --lr 5e-4 --epochs 3 --warmup-epochs 0.1 --augment '{"scale_range": [0.6, 1.6]}' \
    --threads "${THREADS:-1}" --seed "$seed" --out "$run"
bash scripts/multigrasp_finish.sh "$run" 4
echo "wrote $run/multigrasp.onnx and $run/calibrated.pt (shipping: grasp recipe run recipes/multigrasp.yaml)"
