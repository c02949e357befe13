#!/usr/bin/env bash
# The opening-scale sweep in the simulated Baxter cell on VALIDATION objects (random_urdfs 800-899, seed 100),
# the cell's half of the choice (the simulation's half: scripts/opening_sweep.py).  For each K: the checkpoint
# with --opening-scale K, exported, served on loopback, 30 picks.  Writes OUT/cell-K.json and OUT/cell.json.
# Usage: bash scripts/opening_sweep_cell.sh CHECKPOINT OUT [K...]        (from any directory)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
ckpt=$1 out=$2; shift 2
scales=("$@"); [ ${#scales[@]} -gt 0 ] || read -ra scales <<< "$("$PY" -m sim.defaults OPENING_SCALES)"
TRIALS=${TRIALS:-30}
mkdir -p "$out"
for k in "${scales[@]}"; do
  dir="$out/models-$k"; mkdir -p "$dir"
  cp models/objdet-v6.onnx models/singlegrasp-v3.onnx "$dir/"  # no manifest: the service serves every *.onnx
  "$PY" -m grasp_cli calibrate --checkpoint "$ckpt" --opening-scale "$k" --out "$dir/multigrasp.pt" > /dev/null
  "$PY" -m grasp_cli export "$dir/multigrasp.pt" --out "$dir/multigrasp.onnx" --version "sweep-$k" > /dev/null
  "$PY" -m service --models "$dir" --grpc-port 50992 --http-port 18992 --host 127.0.0.1 > "$out/service-$k.log" 2>&1 &
  svc=$!
  trap 'kill $svc 2>/dev/null || true' EXIT
  "$PY" -m robot.cli pick --sim --config robot/configs/sim_fixed_camera.yaml --service 127.0.0.1:50992 \
      --objects validation --trials "$TRIALS" --seed 100 --report "$out/cell-$k.json" > /dev/null
  kill $svc; wait $svc 2>/dev/null || true
done
"$PY" - "$out" "${scales[@]}" <<'PY'
import json, sys
from pathlib import Path
out, scales = Path(sys.argv[1]), sys.argv[2:]
rows = {k: json.loads((out / f"cell-{k}.json").read_text()) for k in scales}
summary = {k: {"lifted": r["success_rate"], "outcomes": r["outcomes"]} for k, r in rows.items()}
(out / "cell.json").write_text(json.dumps(summary, indent=1) + "\n")
for k, r in summary.items():
    print(f"opening x{k}: cell lifted {r['lifted']:.3f} {r['outcomes']}")
PY
