#!/usr/bin/env bash
# objdet v4 (docs/OBJECTS.md, "objdet v4: retrained at the cell's scale"): the detector trained from scratch on the
# top-down tool scenes and on the same kind of scenes rebuilt on the robot cell's table, rendered by its camera and
# framed as the service frames the detector's input (sim.cell.tool_frames), then v3's per-class
# no-false-found thresholds chosen on the validation tool scenes (50000-50599), and the held-out cell-frame figures.
# The checkpoint, $RUN/objdet-v4.pt, is kept as models/checkpoints/objdet-v4.pt (state dict + configs + history):
# v5 fine-tunes it.
# Usage: scripts/objdet_v4.sh [TIME_LIMIT_S=3600] [THREADS=2]   (about 35 min of data on 2 cores, then training)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
LIMIT=${1:-3600}
THREADS=${2:-2}
RUN=runs/objdet4
mkdir -p "$RUN"
# 1. data: 1200 + 200 top-down scenes, 4000 + 200 cell frames (train seeds 0-3999, held-out 0-199: the mAP set,
#    disjoint from the validation 50000+ and the figures' 100000+), two processes side by side; resumable
nice -n 5 "$PY" -m sim.tool_scenes "$RUN/top" --split train --scenes 1200 > "$RUN/gen-top-train.log" 2>&1 &&
  nice -n 5 "$PY" -m sim.tool_scenes "$RUN/top" --split heldout --scenes 200 > "$RUN/gen-top-heldout.log" 2>&1 &&
  nice -n 5 "$PY" -m sim.cell.tool_frames "$RUN/cell" --split train --scenes 2000 --start 2000 \
      > "$RUN/gen-cell-b.log" 2>&1 &
nice -n 5 "$PY" -m sim.cell.tool_frames "$RUN/cell" --split train --scenes 2000 > "$RUN/gen-cell-a.log" 2>&1
nice -n 5 "$PY" -m sim.cell.tool_frames "$RUN/cell" --split heldout --scenes 200 > "$RUN/gen-cell-h.log" 2>&1
wait
# 2. train from scratch, seed 0; the cosine schedule follows the wall-clock budget
"$PY" -m grasp.training.objdet --data "$RUN/top,$RUN/cell" --out "$RUN/train" --epochs 40 --time-limit-s "$LIMIT" \
    --threads "$THREADS" > "$RUN/train.log" 2>&1
cp "$RUN/train/best.pt" "$RUN/objdet-v4.pt"
"$PY" -m export.objdet "$RUN/objdet-v4.pt" "$RUN/objdet.onnx" --version 4-raw > /dev/null
# 3. per-class thresholds on 600 validation scenes' cell frames (the rule of objdet v3, on 3x its validation
#    requests: a threshold above the top of n absent scores is passed by a new one with odds about 1 / (n + 1)),
#    stamped as version 4
nice -n 10 "$PY" loadtest/tools_cell_detect.py --detector "$RUN/objdet.onnx" --start 50000 --scenes 600 --choose \
    --quiet --out docs/objects/detector-v4-cell-validation.json > /dev/null
bash scripts/stamp_detector.sh docs/objects/detector-v4-cell-validation.json "$RUN/objdet.onnx" "$RUN/objdet-v4.onnx" 4
# 4. the held-out scenes' cell frames (the figures); v4 shipped as the detector until v5 (scripts/objdet_v5.sh)
nice -n 10 "$PY" loadtest/tools_cell_detect.py --detector "$RUN/objdet-v4.onnx" --start 100000 --scenes 200 --quiet \
    --out docs/objects/detector-v4-cell-heldout.json --sheet docs/objects/detector-v4-cell-heldout.png > /dev/null
