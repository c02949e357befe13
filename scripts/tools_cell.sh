#!/usr/bin/env bash
# Fetching each of the six tools in the simulated Baxter cell (docs/OBJECTS.md; v1 figures: docs/HISTORY.md, "The simulated Baxter fetching a tool"):
# a service started from this checkout with the shipped models, then for every tool and seed
# `robot pick --sim --object TOOL` on held-out tool scenes (seed k from scene 100000 + 1000 (k - 1), so the seeds
# see different scenes), 20 % of the trials on scenes without the tool.  Reports: results/objects/cell/TOOL-seedK.json,
# the table: results/objects/cell/summary.json (python scripts/tools_cell_table.py).
# Usage: scripts/tools_cell.sh [TRIALS=10] [SEEDS="1 2 3 4"]   (MODELS=folder, OUT=reports folder to change them;
# TOOLS="hammer wrench" for some tools only, e.g. two runs side by side with their own GRPC_PORT / HTTP_PORT;
# RULE=nearest_centroid for the service's other grasp rule on the object; SCENE_BASE=50000 for the validation
# scenes, where a rule or setting is chosen: the figures keep the held-out 100000; ATTEMPTS=N / CARRY=R / NO_REFIT=1 for robot pick --attempts / --carry-speed-ratio / --no-refit;
# FINGER_GAP=M / TIP_CLEARANCE=M for the what-ifs --finger-gap / --tip-clearance: fingers that close to M, tips M up)
set -euo pipefail
cd "$(dirname "$0")/.."
TRIALS=${1:-10}
PY=${PYTHON:-python}
SEEDS=${2:-$("$PY" -m sim.defaults HELDOUT_SEEDS)}
GRPC_PORT=${GRPC_PORT:-50233}
HTTP_PORT=${HTTP_PORT:-18233}
OUT=${OUT:-results/objects/cell}
MODELS=${MODELS:-models}
RULE=${RULE:-highest_score}
SCENE_BASE=${SCENE_BASE:-$("$PY" -m sim.defaults HELDOUT_TOOL_SCENE_START)}
mkdir -p "$OUT" runs/tools-cell
GRASP_SESSIONS=1 nice -n 10 "$PY" -m service --models "$MODELS" --grpc-port "$GRPC_PORT" --http-port "$HTTP_PORT" \
    --host 127.0.0.1 > "runs/tools-cell/service-$GRPC_PORT.log" 2>&1 &
SERVICE=$!
trap 'kill $SERVICE' EXIT
PYTHON=$PY bash scripts/wait_ready.sh "$HTTP_PORT" 120  # models loaded and warm
TOOLS=${TOOLS:-"hammer screwdriver wrench pliers spanner file"}
for tool in $TOOLS; do
  for seed in $SEEDS; do
    nice -n 10 "$PY" -m robot.cli pick --sim --config robot/configs/sim_fixed_camera.yaml ${ATTEMPTS:+--attempts "$ATTEMPTS"} ${CARRY:+--carry-speed-ratio "$CARRY"} ${NO_REFIT:+--no-refit} ${FINGER_GAP:+--finger-gap "$FINGER_GAP"} ${TIP_CLEARANCE:+--tip-clearance "$TIP_CLEARANCE"} \
        --service "127.0.0.1:$GRPC_PORT" --object "$tool" --trials "$TRIALS" --seed "$seed" \
        --scene-start $((SCENE_BASE + 1000 * (seed - 1))) --rule "$RULE" --report "$OUT/$tool-seed$seed.json" \
        > /dev/null 2> "runs/tools-cell/$(basename "$OUT")-$tool-seed$seed.log"
    echo "$tool seed $seed: $(date -u +%T)"
  done
done
"$PY" scripts/tools_cell_table.py "$OUT"
