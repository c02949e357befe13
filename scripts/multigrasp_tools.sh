#!/usr/bin/env bash
# The shipped multi-grasp net fine-tuned with generated scenes added (scripts/train_v5.sh, scripts/train_v6.sh): its
# calibration dropped, 2 epochs over the shared sim scenes, the added scene folders (each repeated as asked) and the
# Cornell crops, then the validation-only opening choice and score calibration (scripts/multigrasp_finish.sh).
# Usage: bash scripts/multigrasp_tools.sh RUN VERSION SEED DIR:REPEAT...   (writes RUN/, models untouched;
# FINISH=0 stops after training)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
run=$1 version=$2 seed=$3
shift 3
data=(../shared/data/sim-scenes) repeat=(1)
for added in "$@"; do
  data+=("${added%:*}") repeat+=("${added##*:}")
done
data+=(../shared/data/cornell-crops) repeat+=(1)
mkdir -p "$run"
# the shipped weights with their opening scale and score map dropped: validation during training measures raw outputs
"$PY" -m grasp_cli calibrate --checkpoint "${INIT:-models/checkpoints/multigrasp-v4.pt}" --reset \
    --out "$run/init.pt" > /dev/null
"$PY" -m grasp_cli train --model multigrasp --init "$run/init.pt" --data "${data[@]}" --data-repeat "${repeat[@]}" \
    --lr 3e-4 --epochs 2 --warmup-epochs 0.1 --augment '{"scale_range": [0.6, 1.6]}' \
    --threads "${THREADS:-2}" --seed "$seed" --out "$run"
[ "${FINISH:-1}" = 0 ] || bash scripts/multigrasp_finish.sh "$run" "$version"
