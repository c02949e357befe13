#!/usr/bin/env bash
# Where a tool can be held, and by which fingers (docs/OBJECTS.md, "Which fingers hold the tools"): 120 generated
# single-tool scenes (seed 11, camera 0.45-0.55 m, randomised physics), 40 antipodal candidates on each tool,
# executed with the cell's fingers (sim generate --fingers cell: its calibration's closed gap, 16 mm, and tips 6 mm
# up), with those fingers closing fully, and with their tips 2 mm up.  The same seed gives the same candidates; only
# the outcomes differ.  About 4 min per geometry on 2 cores.
# Usage: bash scripts/tool_grasps.sh [OUT=runs/tool-grasps]   writes results/objects/tools/tool-grasps.{json,png}
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
OUT=${1:-runs/tool-grasps}
for fingers in "cell" "closes-fully --closed-gap 0" "tips-2mm --tip-clearance 0.002"; do
  set -- $fingers
  name=$1; shift
  "$PY" -m sim generate --out "$OUT/$name" --scenes 120 --min-objects 1 --max-objects 1 --tools 1.0 --antipodal 40 \
      --fingers cell "$@" --camera-height 0.45-0.55 --seed 11 --physics randomised --quiet
done
"$PY" scripts/tool_grasps.py results/objects/tools/tool-grasps \
    "cell=$OUT/cell" "closes-fully=$OUT/closes-fully" "tips-2mm=$OUT/tips-2mm"
