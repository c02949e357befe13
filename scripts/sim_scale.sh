#!/usr/bin/env bash
# Robustness to object scale: the shipped multi-grasp net and the mask heuristic on held-out objects 900-999
# drawn at 0.5x and 2x their usual scale (sim evaluate --object-scale), 30 single-object scenes per seed,
# seeds 1-4.  Writes runs/sim-scale/kK-sS/results.json and results/sim/sim-scale.json.
# Usage: bash scripts/sim_scale.sh [SEEDS...]        (from any directory; MODEL=file.onnx for another model,
# OUT=file.json for its summary, runs under runs/<basename of OUT without .json>/)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
seeds=("$@"); [ ${#seeds[@]} -gt 0 ] || read -ra seeds <<< "$("$PY" -m sim.defaults HELDOUT_SEEDS)"
MODEL=${MODEL:-$("$PY" -m grasp.manifest path multi)} OUT=${OUT:-results/sim/sim-scale.json}
runs=runs/$(basename "$OUT" .json)
for k in 0.5 2.0; do
  for s in "${seeds[@]}"; do
    "$PY" -m sim evaluate --model "$MODEL" --name multigrasp --baselines heuristic --single 30 \
        --clutter 0 --objects held-out --physics randomised --object-scale "$k-$k" --seed "$s" --quiet \
        --out "$runs/k$k-s$s" > /dev/null
  done
done
"$PY" - "$MODEL" "$OUT" "$runs" "${seeds[@]}" <<'PY'
import json, statistics, sys
from pathlib import Path
from sim.defaults import EVAL_OBJECTS
model, summary, runs = sys.argv[1:4]
seeds = sys.argv[4:]
out = {"model": model, "seeds": [int(s) for s in seeds], "objects": EVAL_OBJECTS, "single_scenes_per_seed": 30}
for k in ("0.5", "2.0"):
    for planner in ("multigrasp", "heuristic"):
        rates = [json.loads(Path(f"{runs}/k{k}-s{s}/results.json").read_text())["single"][planner]["success_rate"]
                 for s in seeds]
        out[f"{planner}@x{k}"] = {"per_seed": rates, "mean": statistics.mean(rates), "stdev": statistics.stdev(rates)}
        print(f"x{k} {planner}: {statistics.mean(rates):.3f} ± {statistics.stdev(rates):.3f} {rates}")
Path(summary).write_text(json.dumps(out, indent=1) + "\n")
PY
