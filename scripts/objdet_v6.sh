#!/usr/bin/env bash
# objdet v6 (docs/OBJECTS.md, "objdet v6"): v5's weights exported averaged over the eight symmetries of the input
# (export.objdet --symmetries all), v4's per-class no-false-found thresholds chosen on the validation tool scenes
# 50000-50599, the same counts on the fresh validation scenes 50600-51199 (the choice against v5), and the held-out
# cell-frame figures.
# FINETUNE=1: the variant measured beside it and not shipped: v5 fine-tuned on v5's frames and 2,400 fresh cell
# frames (1,200 with the scene shifted toward the frame's edge, 1,200 not), then the same steps; reports
# docs/objects/detector-v6-finetuned-*.json, nothing held out.
# Usage: scripts/objdet_v6.sh            (about 15 min on 2 cores: the two validation halves side by side)
#        FINETUNE=1 scripts/objdet_v6.sh [TIME_LIMIT_S=2400] [THREADS=2]   (v5's data, resumable, and 2,400 frames
#        more: about 16 min on 2 cores beyond scripts/objdet_v5.sh's data; training; then the steps above)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
LIMIT=${1:-2400}
THREADS=${2:-2}
CKPT=models/checkpoints/objdet-v6.pt  # v5's weights (v5 and v6 share them)
if [ -n "${FINETUNE:-}" ]; then
  RUN=runs/objdet6-ft TAG=v6-finetuned
  DATA=runs/objdet5  # v5's data folders, extended
  SHIFT=0.12  # m per axis, as v5
  mkdir -p "$RUN"
  # 1. data, two processes side by side; resumable (a frame on disk is skipped). v5's sets plus train seeds
  #    5600-6799 shifted and 6800-7999 unshifted; the held-out (mAP) sets are v5's
  { nice -n 5 "$PY" -m sim.cell.tool_frames "$DATA/cut" --split train --scenes 2800 --start 4000 \
        --edge-shift-m "$SHIFT" > "$RUN/gen-cut-train.log" 2>&1 &&
    nice -n 5 "$PY" -m sim.cell.tool_frames "$DATA/cut" --split heldout --scenes 150 --edge-shift-m "$SHIFT" \
        > "$RUN/gen-cut-heldout.log" 2>&1 &&
    nice -n 5 "$PY" -m sim.tool_scenes "$DATA/top" --split train --scenes 400 > "$RUN/gen-top-train.log" 2>&1; } &
  nice -n 5 "$PY" -m sim.cell.tool_frames "$DATA/cell" --split train --scenes 800 > "$RUN/gen-cell-train.log" 2>&1
  nice -n 5 "$PY" -m sim.cell.tool_frames "$DATA/cell" --split train --scenes 1200 --start 6800 \
      > "$RUN/gen-cell-train-2.log" 2>&1
  nice -n 5 "$PY" -m sim.cell.tool_frames "$DATA/cell" --split heldout --scenes 200 \
      > "$RUN/gen-cell-heldout.log" 2>&1
  nice -n 5 "$PY" -m sim.tool_scenes "$DATA/top" --split heldout --scenes 200 > "$RUN/gen-top-heldout.log" 2>&1
  wait
  # 2. fine-tune v5, seed 0, v5's learning rate; the cosine schedule follows the wall-clock budget
  "$PY" -m grasp.training.objdet --data "$DATA/top,$DATA/cell,$DATA/cut" --out "$RUN/train" --init "$CKPT" \
      --lr 0.001 --epochs 40 --time-limit-s "$LIMIT" --threads "$THREADS" > "$RUN/train.log" 2>&1
  CKPT=$RUN/train/best.pt
else
  RUN=runs/objdet6 TAG=v6
  mkdir -p "$RUN"
fi
"$PY" -m export.objdet "$CKPT" "$RUN/objdet.onnx" --version 6-raw --symmetries all > /dev/null
# 3. thresholds on validation scenes 50000-50599 (v4's rule), and the fresh validation scenes 50600-51199 beside
#    them: recall and false found there at those thresholds (v5's: docs/objects/detector-v5-fresh-validation.json)
PYTHON=$PY bash scripts/validate_detector.sh "$RUN/objdet.onnx" "$RUN" "$TAG" 6
[ -n "${FINETUNE:-}" ] && exit 0
# 4. the held-out scenes' cell frames (the figures); shipping is a separate step, through
#    grasp.manifest.ship (models/objdet-v6.onnx; its checkpoint models/checkpoints/objdet-v6.pt)
nice -n 10 "$PY" loadtest/tools_cell_detect.py --detector "$RUN/objdet-v6.onnx" --start 100000 --scenes 200 --quiet \
    --out docs/objects/detector-v6-cell-heldout.json --sheet docs/objects/detector-v6-cell-heldout.png > /dev/null
