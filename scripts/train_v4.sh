#!/usr/bin/env bash
# The shipped v4 multi-grasp net (docs/MODELS.md, docs/SIM.md): v3 fine-tuned on physics-labelled sim scenes
# (successes +1, failures -1) mixed with the Cornell crops; then, on executed trials of validation objects
# 800-899 only (never the held-out 900-999): its opening scale chosen (in the simulation and the simulated
# cell) and its score calibrated (Platt).  About 1 h 15 min on 2 cores (training 55 min).  Usage: bash scripts/train_v4.sh [SEED]       (from any directory)
# Writes runs/v4/multigrasp-sSEED/ and, for seed 0, models/multigrasp.onnx + models/checkpoints/multigrasp.pt.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
seed=${1:-0}
run=runs/v4/multigrasp-s$seed
export_() { "$PY" -m grasp_cli export "$1" --out "$2" --version 4 --data ../shared/data/cornell-crops > /dev/null; }
"$PY" -m grasp_cli train --model multigrasp --init models/checkpoints/multigrasp-v3.pt \
    --data ../shared/data/sim-scenes ../shared/data/cornell-crops --data-repeat 2 1 \
    --lr 5e-4 --epochs 3 --warmup-epochs 0.1 --augment '{"scale_range": [0.6, 1.6]}' \
    --threads "${THREADS:-1}" --seed "$seed" --out "$run"
export_ "$run/best.pt" "$run/raw.onnx"
# the opening scale: validation trials in the simulation and in the simulated cell, one rule (opening_choice.py)
"$PY" scripts/opening_sweep.py "$run/raw.onnx" "$run/opening-sweep" --seed 100
bash scripts/opening_sweep_cell.sh "$run/best.pt" "$run/opening-sweep-cell"
"$PY" scripts/opening_choice.py "$run/opening-sweep/sweep.json" "$run/opening-sweep-cell/cell.json" \
    | tee "$run/opening-choice.txt"
scale=$(tail -1 "$run/opening-choice.txt")
"$PY" -m grasp_cli calibrate --checkpoint "$run/best.pt" --opening-scale "$scale" --out "$run/opened.pt"
export_ "$run/opened.pt" "$run/opened.onnx"
# score calibration trials: ranks 1..5 of every scene, validation objects, another seed than the sweep's
"$PY" -m sim calibrate --model "$run/opened.onnx" --objects 800-899 --seed 101 --single 100 --clutter 20 \
    --ranks 5 --out "$run/calibration-val" --quiet
"$PY" -m grasp_cli calibrate --checkpoint "$run/opened.pt" --trials "$run/calibration-val/trials.json" \
    --out "$run/calibrated.pt"
export_ "$run/calibrated.pt" "$run/multigrasp.onnx"
if [ "$seed" = 0 ]; then
  cp "$run/calibrated.pt" models/checkpoints/multigrasp.pt
  cp "$run/multigrasp.onnx" models/multigrasp.onnx
fi
