#!/usr/bin/env bash
# objdet v5 (docs/OBJECTS.md, "objdet v5: tools cut by the frame's edge"): v4 fine-tuned on cell frames whose
# scene is shifted toward the frame's edge, keeping the tools it cuts (sim.cell.tool_frames --edge-shift-m),
# with fresh unshifted cell frames and top-down scenes beside them so that it keeps what v4 learned; then v4's
# per-class no-false-found thresholds chosen on the same validation tool scenes (50000-50599), and the held-out
# cell-frame figures. Starts from models/checkpoints/objdet-v4.pt (v4); v5's checkpoint is models/checkpoints/objdet-v6.pt (v6 shares it).
# Usage: scripts/objdet_v5.sh [TIME_LIMIT_S=1800] [THREADS=2]   (about 20 min of data on 2 cores, then training)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
LIMIT=${1:-1800}
THREADS=${2:-2}
RUN=runs/objdet5
SHIFT=0.12  # m per axis: about the half-width of the camera's view of the table (0.34 x 0.25 m)
mkdir -p "$RUN"
# 1. data, two processes side by side; resumable. Train seeds 4000-5599 shifted (v4 trained on 0-3999 unshifted),
#    0-799 unshifted, 400 top-down; held-out (the mAP sets) 0-149 shifted, 0-199 unshifted and top-down
{ nice -n 5 "$PY" -m sim.cell.tool_frames "$RUN/cut" --split train --scenes 1600 --start 4000 \
      --edge-shift-m "$SHIFT" > "$RUN/gen-cut-train.log" 2>&1 &&
  nice -n 5 "$PY" -m sim.cell.tool_frames "$RUN/cut" --split heldout --scenes 150 --edge-shift-m "$SHIFT" \
      > "$RUN/gen-cut-heldout.log" 2>&1; } &
nice -n 5 "$PY" -m sim.cell.tool_frames "$RUN/cell" --split train --scenes 800 > "$RUN/gen-cell-train.log" 2>&1
nice -n 5 "$PY" -m sim.cell.tool_frames "$RUN/cell" --split heldout --scenes 200 > "$RUN/gen-cell-heldout.log" 2>&1
nice -n 5 "$PY" -m sim.tool_scenes "$RUN/top" --split train --scenes 400 > "$RUN/gen-top-train.log" 2>&1
nice -n 5 "$PY" -m sim.tool_scenes "$RUN/top" --split heldout --scenes 200 > "$RUN/gen-top-heldout.log" 2>&1
wait
# 2. fine-tune v4, seed 0, a third of v4's learning rate; the cosine schedule follows the wall-clock budget
"$PY" -m grasp.training.objdet --data "$RUN/top,$RUN/cell,$RUN/cut" --out "$RUN/train" --init models/checkpoints/objdet-v4.pt \
    --lr 0.001 --epochs 40 --time-limit-s "$LIMIT" --threads "$THREADS" > "$RUN/train.log" 2>&1
"$PY" -m export.objdet "$RUN/train/best.pt" "$RUN/objdet.onnx" --version 5-raw > /dev/null
# 3. per-class thresholds on the 600 validation scenes' cell frames (v4's rule and scenes), and beside them the
#    600 fresh validation scenes 50600-51199: false found and recall there at those thresholds, as for v4 in
#    docs/objects/edge-margin-validation.json (its first row), so v5 is chosen against v4 on validation only
PYTHON=$PY bash scripts/validate_detector.sh "$RUN/objdet.onnx" "$RUN" v5 5
# 4. the held-out scenes' cell frames (the figures); shipping is a separate step, through
#    grasp.manifest.ship (models/ is written by nothing else)
nice -n 10 "$PY" loadtest/tools_cell_detect.py --detector "$RUN/objdet-v5.onnx" --start 100000 --scenes 200 --quiet \
    --out docs/objects/detector-v5-cell-heldout.json --sheet docs/objects/detector-v5-cell-heldout.png > /dev/null
