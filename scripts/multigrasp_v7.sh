#!/usr/bin/env bash
# Multi-grasp v7 (docs/SIM.md, "v7"): the shipped v4 weights exported averaged over the eight symmetries of the
# input (grasp export --symmetries), as $RUN/multigrasp-avg.onnx beside the plain v4 (served as "multi-avg"; v8
# replaced it in models/, and models/ is written only by a recipe's ship stage).
# No training.  1. the choice on validation objects 800-899 (seeds 100-102): v4, four and eight symmetries;
# 2. the score calibrated on validation trials (seed 101), as v4's was; 3. held out (objects 900-999, seeds 1-4):
# the simulation beside v4 and the mask heuristic, and the calibration.  About 45 min on 2 cores.
# 4. (stage clutter) held-out clutter at 20 scenes a seed, v7, v4 and the heuristic.
# Usage: bash scripts/multigrasp_v7.sh [STAGE...]   (stages: choose calibrate heldout clutter; default all; from any
# directory)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
RUN=${RUN:-runs/mg7}
stages=("$@"); [ ${#stages[@]} -gt 0 ] || stages=(choose calibrate heldout clutter)
mkdir -p "$RUN"
export_() { "$PY" -m grasp_cli export "$1" --out "$2" --version 7 --data ../shared/data/cornell-crops --symmetries "$3" > /dev/null; }
evaluate() {  # NAME MODEL OBJECTS SEED BASELINES OUT SINGLE CLUTTER
  OMP_NUM_THREADS=1 "$PY" -m sim evaluate --model "$2" --name "$1" --objects "$3" --seed "$4" --baselines "$5" \
      --single "$7" --clutter "$8" --physics randomised --quiet --out "$6" > /dev/null
}
side_by_side() {  # V7_RUN V7_BASELINES V4_RUN V4_BASELINES SINGLE CLUTTER: held out, seeds 1-4, two lanes
  for s in 1 2 3 4; do
    evaluate multigrasp-v7 "$RUN/multigrasp-avg.onnx" 900-999 "$s" "$2" "$1-s$s" "$5" "$6" &
    evaluate multigrasp-v4 models/multigrasp-v4.onnx 900-999 "$s" "$4" "$3-s$s" "$5" "$6"
    wait
  done
}
for stage in "${stages[@]}"; do case $stage in
choose)
  export_ models/checkpoints/multigrasp-v4.pt "$RUN/multigrasp-sym8.onnx" all
  export_ models/checkpoints/multigrasp-v4.pt "$RUN/multigrasp-sym4.onnx" h,v,hv
  for s in 100 101 102; do
    evaluate v4 models/multigrasp-v4.onnx 800-899 "$s" heuristic "$RUN/val-v4-s$s" 120 30 &
    evaluate sym8 "$RUN/multigrasp-sym8.onnx" 800-899 "$s" none "$RUN/val-sym8-s$s" 120 30
    wait
    evaluate sym4 "$RUN/multigrasp-sym4.onnx" 800-899 "$s" none "$RUN/val-sym4-s$s" 120 30
  done
  "$PY" scripts/sim_table.py --choose "$RUN"/val-*-s10[0-2] --out docs/figures/multigrasp-v7-choice.json ;;
calibrate)
  "$PY" -m sim calibrate --model "$RUN/multigrasp-sym8.onnx" --objects 800-899 --seed 101 --single 100 --clutter 20 \
      --ranks 5 --out "$RUN/calibration-val" --quiet > /dev/null
  "$PY" -m grasp_cli calibrate --checkpoint models/checkpoints/multigrasp-v4.pt \
      --trials "$RUN/calibration-val/trials.json" --out "$RUN/multigrasp-avg.pt"
  export_ "$RUN/multigrasp-avg.pt" "$RUN/multigrasp-avg.onnx" all ;;
heldout)
  side_by_side "$RUN/heldout-v7" none "$RUN/heldout-v4" heuristic 30 5
  "$PY" scripts/sim_table.py "$RUN"/heldout-*-s[1-4] --out docs/figures/sim-compare-v7.json
  MODEL="$RUN/multigrasp-avg.onnx" OUT=docs/figures/calibration-heldout-v7 bash scripts/calibration_heldout.sh ;;
clutter)
  side_by_side "$RUN/clutter20" heuristic "$RUN/clutter20-v4" none 0 20
  "$PY" scripts/sim_table.py "$RUN"/clutter20-*s[1-4] --out docs/figures/sim-clutter20-v7.json ;;
*) echo "unknown stage $stage (choose calibrate heldout clutter)" >&2; exit 2 ;;
esac; done
