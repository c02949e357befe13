#!/usr/bin/env bash
# Calibration of the shipped multi-grasp score on held-out trials: objects 900-999, randomised physics, ranks 1..5
# of 30 single-object + 5 clutter scenes per seed, seeds 1-4.  Writes runs/calibration-heldout/sS/ and
# results/calibration/calibration-heldout.json + results/calibration/reliability-heldout.png (all seeds pooled).
# Usage: bash scripts/calibration_heldout.sh [SEEDS...]        (from any directory; MODEL=file.onnx for another model,
# OUT=prefix for its figures: OUT.json, OUT.png, runs under runs/<basename of OUT>/; SETUP=family for a setup family's
# scenes, sim.setups, e.g. SETUP=high-tilt OUT=results/calibration/calibration-heldout-high-tilt)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
seeds=("$@"); [ ${#seeds[@]} -gt 0 ] || read -ra seeds <<< "$("$PY" -m sim.defaults HELDOUT_SEEDS)"
MODEL=${MODEL:-$("$PY" -m grasp.manifest path multi)} OUT=${OUT:-results/calibration/calibration-heldout}
runs=runs/$(basename "$OUT")
SETUP=${SETUP:-}
for s in "${seeds[@]}"; do
  "$PY" -m sim calibrate --model "$MODEL" --objects held-out --physics randomised --seed "$s" \
      --single 30 --clutter 5 --ranks 5 --out "$runs/s$s" --quiet ${SETUP:+--setup "$SETUP"} > /dev/null
done
"$PY" - "$MODEL" "$OUT" "$runs" "${SETUP:-nominal}" "${seeds[@]}" <<'PY'
import json, statistics, sys
from pathlib import Path
import numpy as np
from grasp.evaluation.calibration import expected_calibration_error, reliability, reliability_diagram
from sim.defaults import EVAL_OBJECTS
model, out_prefix, runs, setup = sys.argv[1:5]
seeds = [int(s) for s in sys.argv[5:]]
records = [json.loads(Path(f"{runs}/s{s}/trials.json").read_text()) for s in seeds]
per_seed = [r["summary"]["ece"] for r in records]
trials = [t for r in records for t in r["trials"]]
s = np.array([t["score"] for t in trials]); y = np.array([t["lifted"] for t in trials])
top = np.array([t["rank"] == 1 for t in trials])
out = {"model": model, "setup": setup, "seeds": seeds, "objects": EVAL_OBJECTS, "ranks": 5,
       "ece_per_seed": per_seed, "ece_mean": statistics.mean(per_seed), "ece_stdev": statistics.stdev(per_seed),
       "ece_pooled": expected_calibration_error(s, y), "ece_top1_pooled": expected_calibration_error(s[top], y[top]),
       "trials": len(trials), "lift_rate": float(y.mean()), "mean_score": float(s.mean()),
       "reliability": reliability(s, y)}
Path(f"{out_prefix}.json").write_text(json.dumps(out, indent=1) + "\n")
png = "results/calibration/reliability-heldout.png" if out_prefix == "results/calibration/calibration-heldout" else f"{out_prefix}.png"
reliability_diagram(s, y, png, f"{Path(model).stem}, {setup} camera\nheld-out objects {EVAL_OBJECTS}, seeds {', '.join(map(str, seeds))}")
print(json.dumps({k: v for k, v in out.items() if k != "reliability"}))
PY
