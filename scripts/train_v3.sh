#!/usr/bin/env bash
# The shipped v3 recipes (docs/MODELS.md).  Usage: bash scripts/train_v3.sh multigrasp|singlegrasp SEED...
# Seed 0 is the shipped model (its epoch chosen on its validation split); other seeds train the same recipe
# on other object-wise splits and give the figures reported for unseen objects.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
arch=$1; shift
case "$arch" in
  multigrasp) recipe=(--model multigrasp --model-config '{"trunk": "lite0", "head_width": 128}'
                      --backbone-weights imagenet --freeze-layers 5 --anchor-design angles
                      --lr 1e-3 --epochs 3 --warmup-epochs 0.3) ;;
  singlegrasp) recipe=(--model singlegrasp --model-config '{"backbone": "lite0"}' --backbone-weights imagenet
                       --freeze-layers 9 --loss mse --lr 1e-3 --epochs 2 --warmup-epochs 0.3) ;;
  *) echo "usage: $0 multigrasp|singlegrasp SEED..." >&2; exit 2 ;;
esac
for seed in "$@"; do
  "$PY" -m grasp_cli train "${recipe[@]}" --seed "$seed" --threads "${THREADS:-1}" --out "runs/v3/$arch-s$seed"
done
