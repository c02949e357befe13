#!/usr/bin/env bash
# The simulated Baxter cell (robot pick --sim, held-out random_urdfs 900-999) with the shipped models and with
# v3 side by side: seeds 1-4 x 30 trials each (seed 0 was used while developing).  Each model set is served by
# its own service on loopback.  Writes runs/robot-cell/<name>-sS.json, their copies in results/robot/robot-cell/
# and results/robot/robot-pick-sim.json.
# Usage: bash scripts/robot_cell.sh [SEEDS...]        (from any directory; SETS="name:models-folder[:model] ..." for other
# model sets, SUMMARY=file for the summary's path, ATTEMPTS=N / CARRY=R / NO_REFIT=1 for robot pick --attempts /
# --carry-speed-ratio / --no-refit; FINGER_GAP=M / TIP_CLEARANCE=M for the what-ifs --finger-gap / --tip-clearance)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
seeds=("$@"); [ ${#seeds[@]} -gt 0 ] || read -ra seeds <<< "$("$PY" -m sim.defaults HELDOUT_SEEDS)"
TRIALS=${TRIALS:-30}
mkdir -p runs/robot-cell runs/models-v3
cp models/objdet-v6.onnx models/singlegrasp-v3.onnx runs/models-v3/  # no manifest: every *.onnx is served
git show cd1e33f:models/multigrasp.onnx > runs/models-v3/multigrasp.onnx
SETS=${SETS:-"shipped:models v3:runs/models-v3:multi"}  # name:folder[:model the robot asks for, default its own]
SUMMARY=${SUMMARY:-results/robot/robot-pick-sim.json}
for set in $SETS; do
  name=${set%%:*} rest=${set#*:}
  dir=${rest%%:*} model=${rest#"${rest%%:*}"}
  model=${model#:}
  "$PY" -m service --models "$dir" --grpc-port 50991 --http-port 18991 --host 127.0.0.1 \
      > "runs/robot-cell/service-$name.log" 2>&1 &
  svc=$!
  trap 'kill $svc 2>/dev/null || true' EXIT
  PYTHON=$PY bash scripts/wait_ready.sh 18991
  for s in "${seeds[@]}"; do
    "$PY" -m robot.cli pick --sim --config robot/configs/sim_fixed_camera.yaml ${model:+--model "$model"} \
        ${ATTEMPTS:+--attempts "$ATTEMPTS"} ${CARRY:+--carry-speed-ratio "$CARRY"} ${NO_REFIT:+--no-refit} ${FINGER_GAP:+--finger-gap "$FINGER_GAP"} \
        ${TIP_CLEARANCE:+--tip-clearance "$TIP_CLEARANCE"} --service 127.0.0.1:50991 \
        --trials "$TRIALS" --seed "$s" --report "runs/robot-cell/$name-s$s.json" > /dev/null
  done
  kill $svc; wait $svc 2>/dev/null || true
done
"$PY" - "$SUMMARY" "$SETS" "${seeds[@]}" <<'PY'
import json, statistics, sys
from collections import Counter
from pathlib import Path
from sim.defaults import EVAL_OBJECTS
summary, names = Path(sys.argv[1]), [s.split(":")[0] for s in sys.argv[2].split()]
seeds = [int(s) for s in sys.argv[3:]]
out = {"seeds": seeds, "objects": f"random_urdfs {EVAL_OBJECTS} (held out)", "config": "robot/configs/sim_fixed_camera.yaml"}
for name in names:
    reports = [json.loads(Path(f"runs/robot-cell/{name}-s{s}.json").read_text()) for s in seeds]
    rates = [r["success_rate"] for r in reports]
    out[name] = {"model_version": reports[0]["model_version"], "trials_per_seed": reports[0]["trials"],
                 "per_seed": rates, "mean": statistics.mean(rates), "stdev": statistics.stdev(rates),
                 "outcomes": dict(sum((Counter(r["outcomes"]) for r in reports), Counter())),
                 "attempts": reports[0].get("attempts", 1), "finger_gap_m": reports[0].get("finger_gap_m"),
                 "first_attempt_per_seed": [r.get("first_attempt_success_rate") for r in reports]}
    print(name, f"{out[name]['mean']:.3f} ± {out[name]['stdev']:.3f}", rates, out[name]["outcomes"])
summary.write_text(json.dumps(out, indent=1) + "\n")
Path("results/robot/robot-cell").mkdir(parents=True, exist_ok=True)
for name in names:
    for s in seeds:  # the per-trial records, so a rerun can be compared trial by trial
        src = Path(f"runs/robot-cell/{name}-s{s}.json")
        Path(f"results/robot/robot-cell/{src.name}").write_text(src.read_text())
PY
