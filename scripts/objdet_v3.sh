#!/usr/bin/env bash
# objdet v3 (docs/OBJECTS.md, "Per-class thresholds (objdet v3)"): v2's graph and weights (object_scale 0.7), the
# no-false-found rule applied per requested class on the validation tool scenes: for class C the lowest threshold
# (0.01 grid) above every score C got on a validation frame without C, stamped as conf_thresholds; conf_threshold
# stays the global rule's (the fallback for a class with no validation absent-tool request).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
# 1. the cell's frames of validation scenes (heldout 50000-50199, disjoint from the held-out 100000+ and training)
nice -n 10 "$PY" loadtest/tools_cell_detect.py --detector models/objdet.onnx --object-scale 0.7 \
    --start 50000 --scenes 200 --choose --quiet --out docs/objects/detector-cell-validation.json > /dev/null
read -r CONF CONFS < <("$PY" -c "import json; f = json.load(open('docs/objects/detector-cell-validation.json'))\
['framings']['physical']; print(f['chosen_threshold'], json.dumps(f['chosen_thresholds'], separators=(',', ':')))")
# 2. the same graph and weights, metadata conf_threshold (global) and conf_thresholds (per class), version 3
"$PY" -m export.objdet --stamp models/objdet.onnx models/objdet.onnx --version 3 --conf-threshold "$CONF" \
    --conf-thresholds "$CONFS" > /dev/null
# 3. the detector on the held-out scenes' cell frames (the figures)
nice -n 10 "$PY" loadtest/tools_cell_detect.py --start 100000 --scenes 200 --quiet \
    --out docs/objects/detector-cell-heldout.json > /dev/null
echo "conf_threshold $CONF conf_thresholds $CONFS"
