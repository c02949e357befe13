#!/usr/bin/env bash
# Stamp a detector's per-class thresholds, chosen by `loadtest/tools_cell_detect.py --choose` (physical framing),
# into a copy of its ONNX file with a version: the last step of scripts/objdet_v4.sh and objdet_v5.sh.
# Usage: scripts/stamp_detector.sh VALIDATION_REPORT.json SRC.onnx DST.onnx VERSION   (prints the thresholds)
set -euo pipefail
PY=${PYTHON:-python}
REPORT=$1 SRC=$2 DST=$3 VERSION=$4
read -r CONF CONFS < <("$PY" -c "import json, sys; f = json.load(open(sys.argv[1]))['framings']['physical']; \
print(f['chosen_threshold'], json.dumps(f['chosen_thresholds'], separators=(',', ':')))" "$REPORT")
"$PY" -m export.objdet --stamp "$SRC" "$DST" --version "$VERSION" --conf-threshold "$CONF" --conf-thresholds "$CONFS" \
    > /dev/null
echo "conf_threshold $CONF conf_thresholds $CONFS"
