#!/usr/bin/env bash
# Single-grasp ablation (docs/MODELS.md): VGG-19 from scratch vs Lite0 ImageNet, IoU vs MSE loss, one rectangle
# vs K = 6 hypotheses (-k6: winner-takes-all, the most confident served), matched schedules (EPOCHS, default 2),
# per seed (the seed picks the object-wise split).  Usage: [EPOCHS=3] bash scripts/ablation_singlegrasp.sh VARIANT:SEED ...
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
common=(--model singlegrasp --epochs "${EPOCHS:-2}" --warmup-epochs 0.3 --threads "${THREADS:-1}")
lite=(--model-config '{"backbone": "lite0"}' --backbone-weights imagenet --freeze-layers 9 --lr 1e-3)
vgg=(--model-config '{"width_mult": 0.125}' --lr 2e-3)  # the v2 recipe's front, from scratch
for vs in "$@"; do
  v=${vs%%:*}; seed=${vs##*:}
  case "$v" in
    lite-iou) extra=("${lite[@]}" --loss iou) ;;
    lite-mse) extra=("${lite[@]}" --loss mse) ;;
    lite-mse-k6) extra=("${lite[@]}" --loss mse --hypotheses 6) ;;
    lite-iou-k6) extra=("${lite[@]}" --loss iou --hypotheses 6) ;;
    vgg-iou) extra=("${vgg[@]}" --loss iou) ;;
    *) echo "unknown variant $v" >&2; exit 2 ;;
  esac
  "$PY" -m grasp_cli train "${common[@]}" "${extra[@]}" --seed "$seed" --out "runs/ablation-single/$v-s$seed"
done
