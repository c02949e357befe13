#!/usr/bin/env bash
# A detector's per-class thresholds and its choice, on validation tool scenes only (docs/OBJECTS.md, "objdet v5",
# "objdet v6"): v4's no-false-found rule on the cell frames of scenes 50000-50599, the recall and absent tools found
# at those thresholds on the fresh scenes 50600-51199 (the two halves side by side), then the thresholds stamped
# into a copy with a version. Writes docs/objects/detector-TAG-cell-validation.json (the choice of thresholds),
# docs/objects/detector-TAG-fresh-validation.json (the comparison), RUN/validation-*.json and RUN/objdet-vVERSION.onnx.
# Usage: scripts/validate_detector.sh RAW.onnx RUN TAG VERSION   (about 15 min on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
RAW=$1 RUN=$2 TAG=$3 VERSION=$4
nice -n 10 "$PY" loadtest/tools_cell_detect.py --detector "$RAW" --start 50000 --scenes 600 --choose \
    --detections --quiet --out "$RUN/validation-a.json" > /dev/null &
nice -n 10 "$PY" loadtest/tools_cell_detect.py --detector "$RAW" --start 50600 --scenes 600 \
    --detections --quiet --out "$RUN/validation-b.json" > /dev/null
wait
"$PY" scripts/join_validation.py "$RUN/validation-a.json" "$RUN/validation-b.json" \
    --slim "docs/objects/detector-$TAG-cell-validation.json" --out "$RUN/validation-1200.json"
"$PY" scripts/edge_margin.py "$RUN/validation-1200.json" --margins "" --out "docs/objects/detector-$TAG-fresh-validation.json"
bash scripts/stamp_detector.sh "docs/objects/detector-$TAG-cell-validation.json" "$RAW" "$RUN/objdet-v$VERSION.onnx" "$VERSION"
