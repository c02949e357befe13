#!/usr/bin/env bash
# The shipped v4 multi-grasp net (docs/MODELS.md, docs/SIM.md): v3 fine-tuned on physics-labelled sim scenes
# (successes +1, failures -1) mixed with the Cornell crops, then its score calibrated on executed trials of
# validation objects 800-899 (never the held-out 900-999).  Usage: bash scripts/train_v4.sh [SEED]
# Writes runs/v4/ and, for seed 0, models/multigrasp.onnx + models/checkpoints/multigrasp.pt.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
seed=${1:-0}
run=runs/v4/multigrasp-s$seed
"$PY" -m grasp_cli train --model multigrasp --init models/checkpoints/multigrasp-v3.pt \
    --data ../shared/data/sim-scenes ../shared/data/cornell-crops --data-repeat 2 1 \
    --lr 5e-4 --epochs 3 --warmup-epochs 0.1 --augment '{"scale_range": [0.6, 1.6]}' \
    --threads "${THREADS:-1}" --seed "$seed" --out "$run"
"$PY" -m grasp_cli export "$run/best.pt" --out "$run/raw.onnx" --version 4 --data ../shared/data/cornell-crops
# calibration trials on validation objects (seed 100: no evaluation seed), ranks 1..5 of every scene
"$PY" -m sim calibrate --model "$run/raw.onnx" --objects 800-899 --seed 100 --single 150 --clutter 30 \
    --ranks 5 --out "$run/calibration-val" --quiet
"$PY" -m grasp_cli calibrate --checkpoint "$run/best.pt" --trials "$run/calibration-val/trials.json" \
    --out "$run/calibrated.pt"
"$PY" -m grasp_cli export "$run/calibrated.pt" --out "$run/multigrasp.onnx" --version 4 \
    --data ../shared/data/cornell-crops
if [ "$seed" = 0 ]; then
  cp "$run/calibrated.pt" models/checkpoints/multigrasp.pt
  cp "$run/multigrasp.onnx" models/multigrasp.onnx
fi
