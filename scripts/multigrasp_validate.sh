#!/usr/bin/env bash
# A candidate model set in the simulated cell on validation data only (where a model is chosen; the figures keep
# the held-out scenes and objects): the six tools on validation tool scenes (seeds 1-2 x 30 trials from scene 50000,
# two services side by side) and random_urdfs 800-899 (seeds 100-101 x 30).  About 15 min on 2 cores.
# Usage: bash scripts/multigrasp_validate.sh MODELS OUT     (MODELS: a models folder; writes OUT/tools/, OUT/objects-sS.json;
# ATTEMPTS=N / CARRY=R / NO_REFIT=1 for robot pick --attempts / --carry-speed-ratio / --no-refit)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
models=$1 out=$2
mkdir -p "$out/tools" runs/robot-cell
export PYTHON=$PY MODELS=$models OUT=$out/tools SCENE_BASE=$("$PY" -m sim.defaults VALIDATION_TOOL_SCENE_START)
TOOLS="hammer screwdriver wrench" GRPC_PORT=50311 HTTP_PORT=18311 bash scripts/tools_cell.sh 30 "1 2" > "$out/tools-a.log" &
a=$!
TOOLS="pliers spanner file" GRPC_PORT=50312 HTTP_PORT=18312 bash scripts/tools_cell.sh 30 "1 2" > "$out/tools-b.log"
wait $a
"$PY" scripts/tools_cell_table.py "$out/tools" > "$out/tools.md"
"$PY" -m service --models "$models" --grpc-port 50313 --http-port 18313 --host 127.0.0.1 > "$out/service.log" 2>&1 &
svc=$!
trap 'kill $svc 2>/dev/null || true' EXIT
PYTHON=$PY bash scripts/wait_ready.sh 18313
for s in 100 101; do
  "$PY" -m robot.cli pick --sim --config robot/configs/sim_fixed_camera.yaml \
      ${ATTEMPTS:+--attempts "$ATTEMPTS"} ${CARRY:+--carry-speed-ratio "$CARRY"} ${NO_REFIT:+--no-refit} --service 127.0.0.1:50313 \
      --objects validation --trials 30 --seed "$s" --report "$out/objects-s$s.json" > /dev/null 2> "$out/objects-s$s.log"
done
"$PY" - "$out" <<'PY'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
tools = json.loads((out / "tools" / "summary.json").read_text())
objects = [json.loads((out / f"objects-s{s}.json").read_text()) for s in (100, 101)]
print(json.dumps({
    "tools_delivered": {t: v["present_outcomes"].get("delivered", 0) for t, v in tools.items()},
    "tools_present": sum(v["present_trials"] for v in tools.values()),
    "absent_moved": sum(v["absent_moved"] for v in tools.values()),
    "tools_delivered_first_attempt": {t: v["first_attempt_delivered"] for t, v in tools.items()},
    "objects_lifted": sum(rec["outcome"] == "lifted" for r in objects for rec in r["records"]),
    "objects_lifted_first_attempt": sum(r.get("first_attempt_successes", 0) for r in objects),
    "objects_trials": sum(r["trials"] for r in objects),
}, indent=1))
PY
