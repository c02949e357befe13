#!/usr/bin/env bash
# objdet v2 (docs/OBJECTS.md, "The detector in the robot cell"): the v1 weights (no checkpoint of v1 is kept, so no
# fine-tune) with the scale they were trained at stated in the metadata, so the service frames the detector's
# input at the grasp net's metres per pixel, and the confidence threshold chosen on validation tool scenes.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
# 1. the cell's frames of validation scenes (heldout 50000-50199, disjoint from the held-out 100000+ and the training
#    split): the lowest threshold (0.01 grid) above every absent-tool score; v1 states no object scale: 0.7
nice -n 10 "$PY" loadtest/tools_cell_detect.py --detector models/objdet.onnx --object-scale 0.7 \
    --start 50000 --scenes 200 --choose --quiet --out docs/objects/detector-cell-validation.json > /dev/null
CONF=$("$PY" -c "import json; print(json.load(open('docs/objects/detector-cell-validation.json'))['framings']['physical']['chosen_threshold'])")
# 2. the same graph and weights, metadata object_scale 0.7 and conf_threshold, version 2
"$PY" -m export.objdet --stamp models/objdet.onnx models/objdet.onnx --version 2 --conf-threshold "$CONF" > /dev/null
# 3. the detector on the held-out scenes' cell frames (the figures)
nice -n 10 "$PY" loadtest/tools_cell_detect.py --start 100000 --scenes 200 --quiet \
    --out docs/objects/detector-cell-heldout.json > /dev/null
echo "conf_threshold $CONF"
