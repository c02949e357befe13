#!/usr/bin/env bash
# Simulated grasp success of multi-grasp v4 (shipped as `multi` until v10), v3 and the mask heuristic, side by side:
# held-out objects 900-999, randomised physics, 30 single-object + 5 clutter scenes per seed, seeds 1-4
# (none used to choose a model).  Writes runs/sim-compare/sS-*/results.json and results/sim/sim-compare.json.
# Usage: bash scripts/sim_compare.sh [SEEDS...]        (from any directory)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
seeds=("$@"); [ ${#seeds[@]} -gt 0 ] || read -ra seeds <<< "$("$PY" -m sim.defaults HELDOUT_SEEDS)"
mkdir -p runs && git show cd1e33f:models/multigrasp.onnx > runs/multigrasp-v3.onnx   # v3 as shipped before v4
git show 4b22895:models/multigrasp-v4.onnx > runs/multigrasp-v4.onnx   # v4 as shipped before v10
common=(--single 30 --clutter 5 --objects held-out --physics randomised --quiet)
for s in "${seeds[@]}"; do
  "$PY" -m sim evaluate --model runs/multigrasp-v4.onnx --name multigrasp-v4 --baselines heuristic "${common[@]}" \
      --seed "$s" --out "runs/sim-compare/s$s-v4"
  "$PY" -m sim evaluate --model runs/multigrasp-v3.onnx --name multigrasp-v3 --baselines none "${common[@]}" \
      --seed "$s" --out "runs/sim-compare/s$s-v3"
done
"$PY" - "${seeds[@]}" <<'PY'
import json, sys
from pathlib import Path
from sim.choice import seed_table
from sim.defaults import RESULTS
results = [json.loads(Path(f"runs/sim-compare/s{s}-{part}/{RESULTS}").read_text())
           for s in sys.argv[1:] for part in ("v4", "v3")]
out = {p: {k: {f: row[f] for f in ("per_seed", "mean", "stdev")} for k, row in m.items()}
       for p, m in seed_table(results).items()}
out["seeds"] = [int(s) for s in sys.argv[1:]]
Path("results/sim/sim-compare.json").write_text(json.dumps(out, indent=2))
for p, m in out.items():
    if p != "seeds":
        print(p, {k: f"{v['mean']:.3f} ± {v['stdev']:.3f}" for k, v in m.items()})
PY
