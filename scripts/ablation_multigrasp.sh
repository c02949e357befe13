#!/usr/bin/env bash
# Multi-grasp v3 ablation (docs/MODELS.md): each change alone on the Lite0 base, matched 2-epoch schedules.
# Usage: bash scripts/ablation_multigrasp.sh VARIANT...   (from any directory; runs/ablation/VARIANT)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
base=(--model multigrasp --model-config '{"trunk": "lite0", "head_width": 128}' --backbone-weights imagenet
      --freeze-layers 5 --lr 1e-3 --epochs 2 --warmup-epochs 0.3 --seed 0 --threads "${THREADS:-1}")
for v in "$@"; do
  case "$v" in
    kmeans) extra=(--anchor-design kmeans) ;;
    angles) extra=(--anchor-design angles) ;;
    no-iou) extra=(--anchor-design angles --multi-loss '{"w_iou": 0}') ;;
    iou-score) extra=(--anchor-design angles --multi-loss '{"score_target": "iou"}') ;;
    ignore) extra=(--anchor-design angles --ignore-radius 1) ;;
    *) echo "unknown variant $v" >&2; exit 2 ;;
  esac
  "$PY" -m grasp_cli train "${base[@]}" "${extra[@]}" --out "runs/ablation/$v"
done
