#!/usr/bin/env bash
# After training a multi-grasp net on physics labels (scripts/train_v4.sh, scripts/train_v5.sh): on executed trials
# of validation objects 800-899 only (never the held-out 900-999), its opening scale chosen (in the simulation and
# the simulated cell) and its score calibrated (Platt); about 25 min on 2 cores.
# Usage: bash scripts/multigrasp_finish.sh RUN VERSION     (RUN holds best.pt; writes RUN/multigrasp.onnx)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
run=$1 version=$2
export_() { "$PY" -m grasp_cli export "$1" --out "$2" --version "$version" --data ../shared/data/cornell-crops > /dev/null; }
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
