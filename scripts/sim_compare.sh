#!/usr/bin/env bash
# Simulated grasp success of the shipped multi-grasp net (v4), v3 and the mask heuristic, side by side:
# held-out objects 900-999, randomised physics, 30 single-object + 5 clutter scenes per seed, seeds 1-4
# (none used to choose a model).  Writes runs/sim-compare/sS-*/results.json and results/sim/sim-compare.json.
# Usage: bash scripts/sim_compare.sh [SEEDS...]        (from any directory)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
seeds=("$@"); [ ${#seeds[@]} -gt 0 ] || seeds=(1 2 3 4)
mkdir -p runs && git show cd1e33f:models/multigrasp.onnx > runs/multigrasp-v3.onnx   # v3 as shipped before v4
common=(--single 30 --clutter 5 --objects held-out --physics randomised --quiet)
for s in "${seeds[@]}"; do
  "$PY" -m sim evaluate --model models/multigrasp-v4.onnx --name multigrasp-v4 --baselines heuristic "${common[@]}" \
      --seed "$s" --out "runs/sim-compare/s$s-v4"
  "$PY" -m sim evaluate --model runs/multigrasp-v3.onnx --name multigrasp-v3 --baselines none "${common[@]}" \
      --seed "$s" --out "runs/sim-compare/s$s-v3"
done
"$PY" - "${seeds[@]}" <<'PY'
import json, statistics, sys
from pathlib import Path
rows = {}
for s in sys.argv[1:]:
    for part in ("v4", "v3"):
        res = json.loads(Path(f"runs/sim-compare/s{s}-{part}/results.json").read_text())
        for planner in res["single"]:
            for key, table in (("single_success", "single"), ("clutter_attempt_success", "clutter")):
                rate = res[table][planner]["attempt_success_rate" if table == "clutter" else "success_rate"]
                rows.setdefault(planner, {}).setdefault(key, []).append(rate)
out = {p: {k: {"per_seed": v, "mean": statistics.mean(v), "stdev": statistics.stdev(v)} for k, v in m.items()}
       for p, m in rows.items()}
out["seeds"] = [int(s) for s in sys.argv[1:]]
Path("results/sim/sim-compare.json").write_text(json.dumps(out, indent=2))
for p, m in out.items():
    if p != "seeds":
        print(p, {k: f"{v['mean']:.3f} ± {v['stdev']:.3f}" for k, v in m.items()})
PY
